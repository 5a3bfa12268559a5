"""Losses of Eq. 6 and Section 5.2: L = L_r + lambda_aux * L_aux + L_SF."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sfjax import networks
from sfjax import tasks as tasks_lib
from sfjax.buffer import Transition
from sfjax.config import Config, LossWeights


def transition_features(params: dict, cfg: Config, library: tasks_lib.Task, batch: Transition) -> jax.Array:
    """phi(s, a) of each sampled transition: (B, d)."""
    if cfg.features == "reward":
        return networks.reward_features(library, batch.next_obs)
    phi_all = networks.features(params, cfg, batch.obs)
    return jnp.take_along_axis(phi_all, batch.action[:, None, None], axis=1)[:, 0]


def reward_loss(phi: jax.Array, w: jax.Array, batch: Transition) -> jax.Array:
    """L_r: phi(s, a)^T w_task ~ r, each transition training the vector of its own task."""
    pred = jnp.sum(phi * w[batch.task], axis=-1)
    return jnp.mean((pred - batch.reward) ** 2)


def aux_loss(params: dict, cfg: Config, phi: jax.Array, batch: Transition, weights: LossWeights) -> jax.Array:
    """L_aux = (1 - lambda_fw) ||s_hat - s|| + lambda_fw ||s'_hat - s'||, from phi(s, a)."""
    recon, forward = networks.AuxHeads(cfg.aux_hidden).apply(params["aux"], phi)
    l_rec = jnp.mean(jnp.linalg.norm(recon - batch.obs, axis=-1))
    l_fw = jnp.mean(jnp.linalg.norm(forward - batch.next_obs, axis=-1))
    return (1.0 - weights.lambda_fw) * l_rec + weights.lambda_fw * l_fw


def forced_bellman_target(phi: jax.Array, psi_next: jax.Array, w: jax.Array, gamma: float) -> jax.Array:
    """phi(s, a) + gamma * Psi_j^-(s', a*_j), a*_j = argmax_a Psi_j^-(s', a)^T w_j.

    phi: (B, d); psi_next: (B, D, K, d) from the target network; w: (D, d). Returns (B, D, d).
    """
    a_star = jnp.argmax(jnp.einsum("bjkd,jd->bjk", psi_next, w), axis=-1)
    psi_star = jnp.take_along_axis(psi_next, a_star[..., None, None], axis=2)[:, :, 0]
    return phi[:, None, :] + gamma * psi_star


def sf_loss(params, target_params, cfg, num_skills, phi, batch, weights) -> jax.Array:
    """L_SF: Q-learning on the successor features of every trained skill, on every transition.

    The library phase trains the library's skills, each with its own w_j; fine-tuning trains the
    new skills alone, each with its new task's w'.
    """
    if cfg.train == "finetune":  # phi is frozen, so detach does not matter
        sf = lambda p, obs, detach=1.0: networks.new_successor_features(p, cfg, num_skills, obs)
        w = params["w"]
    else:
        sf = lambda p, obs, detach=1.0: networks.successor_features(p, cfg, num_skills, obs, detach)
        w = params["w"][:num_skills]
    psi = sf(params, batch.obs, weights.detach)
    psi_sa = jnp.take_along_axis(psi, batch.action[:, None, None, None], axis=2)[:, :, 0]
    psi_next = sf(target_params, batch.next_obs)
    target = jax.lax.stop_gradient(forced_bellman_target(phi, psi_next, w, cfg.gamma))
    return jnp.mean(jnp.sum((target - psi_sa) ** 2, axis=-1))


def total_loss(params, target_params, batch, cfg: Config, weights: LossWeights, library: tasks_lib.Task):
    """Returns (L, [L_r, L_aux, L_SF]). A transfer phase (cfg.train == "w") needs L_r alone;
    fine-tuning (cfg.train == "finetune") L_r and the new skills' L_SF, phi being frozen."""
    num_skills = tasks_lib.num_tasks(library)
    phi = transition_features(params, cfg, library, batch)
    l_r = reward_loss(phi, params["w"], batch)
    zero = jnp.zeros(())
    if cfg.train == "w":
        return l_r, jnp.stack([l_r, zero, zero])
    learns_phi = cfg.features == "learnt" and cfg.train == "all"
    l_aux = aux_loss(params, cfg, phi, batch, weights) if learns_phi else zero
    l_sf = sf_loss(params, target_params, cfg, num_skills, phi, batch, weights)
    return l_r + weights.lambda_aux * l_aux + l_sf, jnp.stack([l_r, l_aux, l_sf])
