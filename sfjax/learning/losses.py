"""Losses of Eq. 6 and Section 5.2: L = L_r + lambda_aux * L_aux + L_SF.

Which terms apply is read from the agent's ``learns`` set: L_aux where the auxiliary heads
learn, L_SF of the library's skills where "psi" learns or of the new skills where "psi_new"
does; a transfer that learns w alone has L_r alone.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sfjax.config import LossWeights
from sfjax.learning.buffer import Transition


def reward_loss(phi: jax.Array, w: jax.Array, batch: Transition) -> jax.Array:
    """L_r: phi(s, a)^T w_task ~ r, each transition training the vector of its own task."""
    pred = jnp.sum(phi * w[batch.task], axis=-1)
    return jnp.mean((pred - batch.reward) ** 2)


def aux_loss(agent, params: dict, phi: jax.Array, batch: Transition, weights: LossWeights) -> jax.Array:
    """L_aux = (1 - lambda_fw) ||s_hat - s|| + lambda_fw ||s'_hat - s'||, from phi(s, a)."""
    recon, forward = agent.aux_net.apply(params["aux"], phi)
    l_rec = jnp.mean(jnp.linalg.norm(recon - batch.obs, axis=-1))
    l_fw = jnp.mean(jnp.linalg.norm(forward - batch.next_obs, axis=-1))
    return (1.0 - weights.lambda_fw) * l_rec + weights.lambda_fw * l_fw


def bellman_target(phi: jax.Array, psi_next: jax.Array, w: jax.Array, gamma: float) -> jax.Array:
    """phi(s, a) + gamma * Psi_j^-(s', a*_j), a*_j = argmax_a Psi_j^-(s', a)^T w_j.

    phi: (B, d); psi_next: (B, D, K, d) from the target network; w: (D, d). Returns (B, D, d).
    """
    a_star = jnp.argmax(jnp.einsum("bjkd,jd->bjk", psi_next, w), axis=-1)
    psi_star = jnp.take_along_axis(psi_next, a_star[..., None, None], axis=2)[:, :, 0]
    return phi[:, None, :] + gamma * psi_star


def sf_loss(agent, params: dict, target_params: dict, phi: jax.Array, batch: Transition,
            weights: LossWeights) -> jax.Array:
    """L_SF: Q-learning on the successor features of every trained skill, on every transition.

    The library phase trains the library's skills, each with its own w_j; fine-tuning trains the
    new skills alone, each with its new task's w' (phi is frozen, so detach does not matter).

    Psi is the agent's (``Agent.successor_features``): forced, Psi(s, a) = phi(s, a) + gamma N(s, a).
    The target's first term is the current phi(s, a), the same as Psi(s, a)'s own, so the two cancel
    and the SF network N regresses on Psi^-(s', a*) alone (the loss scaled by gamma^2, which Adam
    does not see): the paper's "predicting the next state-action SFs". The target network's phi^-
    and N^- give Psi^-(s', .): a target phi^-(s, a) in the first term would not cancel, and N would
    have to predict phi's drift since the last target copy.
    """
    if "psi_new" in agent.learns:
        sf = lambda p, obs, detach=1.0: agent.new_successor_features(p, obs)
        w = params["w"]
    else:
        sf = agent.successor_features
        w = params["w"][:agent.num_skills]
    psi = sf(params, batch.obs, weights.detach)
    psi_sa = jnp.take_along_axis(psi, batch.action[:, None, None, None], axis=2)[:, :, 0]
    psi_next = sf(target_params, batch.next_obs)
    target = jax.lax.stop_gradient(bellman_target(phi, psi_next, w, agent.cfg.gamma))
    return jnp.mean(jnp.sum((target - psi_sa) ** 2, axis=-1))


def total_loss(agent, params: dict, target_params: dict, batch: Transition, weights: LossWeights):
    """Returns (L, [L_r, L_aux, L_SF]) of an ``sfjax.learning.agent.Agent``."""
    phi = agent.transition_features(params, batch)
    l_r = reward_loss(phi, params["w"], batch)
    zero = jnp.zeros(())
    if not agent.learns & {"psi", "psi_new"}:
        return l_r, jnp.stack([l_r, zero, zero])
    l_aux = aux_loss(agent, params, phi, batch, weights) if "aux" in agent.learns else zero
    l_sf = sf_loss(agent, params, target_params, phi, batch, weights)
    return l_r + weights.lambda_aux * l_aux + l_sf, jnp.stack([l_r, l_aux, l_sf])
