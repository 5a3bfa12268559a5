"""Networks: transition features phi(s, a), auxiliary heads, successor features Psi_j(s, a), GPI.

Modules only, sized by their fields; ``sfjax.learning.agent`` builds them once from a config and an env
value and holds their ``apply`` functions. Parameters are one dict {"phi", "aux", "psi", "w"};
reward-based agents have empty "phi" and "aux" entries. Fine-tuning after transfer adds
"psi_new", the successor features of one new skill per new task.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from sfjax import tasks as tasks_lib
from sfjax.envs.base import Env


class MLP(nn.Module):
    widths: tuple[int, ...]

    @staticmethod
    def head_name(widths: tuple[int, ...]) -> str:
        """Flax's name for the output layer of MLP(widths), which fine-tuning copies."""
        return f"Dense_{len(widths) - 1}"

    @nn.compact
    def __call__(self, x):
        for w in self.widths[:-1]:
            x = nn.tanh(nn.Dense(w)(x))
        return nn.Dense(self.widths[-1])(x)


class FeatureNet(nn.Module):
    """phi(s, .): a tanh layer of K x d units reshaped to one d-vector per action."""

    d: int
    hidden: int
    num_actions: int

    @nn.compact
    def __call__(self, obs):
        out = nn.tanh(MLP((self.hidden, self.hidden, self.num_actions * self.d))(obs))
        return out.reshape(*obs.shape[:-1], self.num_actions, self.d)


class AuxHeads(nn.Module):
    """Reconstruction s_hat and forward prediction s'_hat, both from phi(s, a)."""

    hidden: int
    obs_dim: int

    @nn.compact
    def __call__(self, phi):
        recon = MLP((self.hidden, self.obs_dim), name="reconstruction")(phi)
        forward = MLP((self.hidden, self.obs_dim), name="forward")(phi)
        return recon, forward


class SFNet(nn.Module):
    """The SF network for D skills: a shared body with one K x d head per skill (fused in one
    layer). Its output is Psi_j(s, .) itself, or N_j(s, .) of a forced Psi = phi + gamma N
    (``Agent.successor_features`` composes it)."""

    num_skills: int
    d: int
    hidden: int
    num_actions: int

    @property
    def widths(self) -> tuple[int, ...]:
        return self.hidden, self.hidden, self.num_skills * self.num_actions * self.d

    @nn.compact
    def __call__(self, x):
        out = MLP(self.widths, name="MLP_0")(x)
        return out.reshape(*x.shape[:-1], self.num_skills, self.num_actions, self.d)

    def copies_of_skill_0(self, psi_params: dict, num_new: int) -> dict:
        """Parameters of an SFNet of ``num_new`` skills, each a copy of this one's skill 0 (body and
        head). Works with leading (seed) axes."""
        head = MLP.head_name(self.widths)
        size = self.num_actions * self.d

        def first_head(x):
            heads = x.reshape(*x.shape[:-1], self.num_skills, size)[..., :1, :]
            return jnp.repeat(heads, num_new, axis=-2).reshape(*x.shape[:-1], num_new * size)

        body = psi_params["params"]["MLP_0"]
        return {"params": {"MLP_0": {**body, head: jax.tree.map(first_head, body[head])}}}


def reward_features(library: tasks_lib.Task, next_obs: jax.Array, env: Env) -> jax.Array:
    """phi(s, a) = [r_1, ..., r_D](s, a, s') of reward-based agents: (..., D)."""
    fn = lambda o: tasks_lib.rewards(library, o, env)
    for _ in range(next_obs.ndim - 1):
        fn = jax.vmap(fn)
    return fn(next_obs)


def skill_values(psi: jax.Array, w: jax.Array, skill_mask: jax.Array) -> jax.Array:
    """Psi_j(s, a)^T w of every skill j, -inf where skill_mask forbids j: (..., D, K).

    psi: (..., D, K, d); w: (..., d); skill_mask: (..., D), True where the skill may be used.
    A library skill uses only itself (an identity mask); transfer uses every skill (GPI).
    """
    q = jnp.einsum("...jkd,...d->...jk", psi, w)
    return jnp.where(skill_mask[..., None], q, -jnp.inf)


def gpi_values(psi: jax.Array, w: jax.Array, skill_mask: jax.Array) -> jax.Array:
    """Q(s, a) = max over allowed skills j of Psi_j(s, a)^T w: (..., K)."""
    return skill_values(psi, w, skill_mask).max(axis=-2)
