"""The agent and its learning: phi, Psi and the auxiliary heads (Flax), the agent resolved once
from its config (acting by GPI over a skill mask, one gradient step, the least-squares fit of w),
the losses L_r, L_aux and L_SF, and the replay buffer. Pure functions of arrays; imports only
``sfjax.config``, ``sfjax.tasks`` and ``sfjax.envs``."""
