"""Networks: transition features phi(s, a), successor features Psi_j(s, a), GPI.

Parameters are one dict {"phi", "aux", "psi", "w"}; reward-based agents have empty "phi" and
"aux" entries, so every agent shares the same functions below. Fine-tuning after transfer adds
"psi_new", the successor features of one new skill per new task.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from sfjax import tasks as tasks_lib
from sfjax.config import Config
from sfjax.envs import reacher

K = reacher.NUM_ACTIONS


class MLP(nn.Module):
    widths: tuple[int, ...]

    @nn.compact
    def __call__(self, x):
        for w in self.widths[:-1]:
            x = nn.tanh(nn.Dense(w)(x))
        return nn.Dense(self.widths[-1])(x)


class FeatureNet(nn.Module):
    """phi(s, .): a tanh layer of K x d units reshaped to one d-vector per action."""

    d: int
    hidden: int

    @nn.compact
    def __call__(self, obs):
        out = nn.tanh(MLP((self.hidden, self.hidden, K * self.d))(obs))
        return out.reshape(*obs.shape[:-1], K, self.d)


class AuxHeads(nn.Module):
    """Reconstruction s_hat and forward prediction s'_hat, both from phi(s, a)."""

    hidden: int

    @nn.compact
    def __call__(self, phi):
        recon = MLP((self.hidden, reacher.OBS_DIM), name="reconstruction")(phi)
        forward = MLP((self.hidden, reacher.OBS_DIM), name="forward")(phi)
        return recon, forward


class SFNet(nn.Module):
    """Psi_j(s, .) for D skills: a shared body with one K x d head per skill (fused in one layer)."""

    num_skills: int
    d: int
    hidden: int

    @nn.compact
    def __call__(self, x):
        out = MLP((self.hidden, self.hidden, self.num_skills * K * self.d))(x)
        return out.reshape(*x.shape[:-1], self.num_skills, K, self.d)


def feature_dim(cfg: Config, num_skills: int) -> int:
    return num_skills if cfg.features == "reward" else cfg.d


def init_params(key: jax.Array, cfg: Config, num_skills: int, num_tasks: int) -> dict:
    k_phi, k_aux, k_psi = jax.random.split(key, 3)
    obs = jnp.zeros(reacher.OBS_DIM)
    d = feature_dim(cfg, num_skills)
    params = {"phi": {}, "aux": {}, "w": jnp.zeros((num_tasks, d))}
    if cfg.features == "learnt":
        params["phi"] = FeatureNet(d, cfg.hidden).init(k_phi, obs)
        params["aux"] = AuxHeads(cfg.aux_hidden).init(k_aux, jnp.zeros(d))
        psi_in = jnp.zeros(K * d)
    else:
        psi_in = obs
    params["psi"] = SFNet(num_skills, d, cfg.hidden).init(k_psi, psi_in)
    return params


def features(params: dict, cfg: Config, obs: jax.Array) -> jax.Array:
    """phi(s, .) of learnt features: (..., K, d)."""
    return FeatureNet(cfg.d, cfg.hidden).apply(params["phi"], obs)


def reward_features(library: tasks_lib.Task, next_obs: jax.Array) -> jax.Array:
    """phi(s, a) = [r_1, ..., r_D](s, a, s') of reward-based agents: (..., D)."""
    fn = lambda o: tasks_lib.rewards(library, o)
    for _ in range(next_obs.ndim - 1):
        fn = jax.vmap(fn)
    return fn(next_obs)


def sf_input(params: dict, cfg: Config, obs: jax.Array, detach: jax.Array = 1.0) -> jax.Array:
    """What Psi reads: phi(s, .) flattened for learnt features, s itself for reward features.

    ``detach`` = 1 stops Psi's gradient at phi, 0 lets it flow into phi. The blend keeps both
    variants on one vmapped axis: the forward value is the same, only the gradient is scaled.
    """
    if cfg.features == "reward":
        return obs
    phi = features(params, cfg, obs)
    phi = detach * jax.lax.stop_gradient(phi) + (1.0 - detach) * phi
    return phi.reshape(*obs.shape[:-1], -1)


def _heads(psi_params: dict, d: int) -> int:
    return psi_params["params"]["MLP_0"]["Dense_2"]["bias"].shape[-1] // (K * d)


def _new_heads(params: dict, cfg: Config, d: int, x: jax.Array) -> jax.Array:
    return SFNet(_heads(params["psi_new"], d), d, cfg.hidden).apply(params["psi_new"], x)


def new_successor_features(params: dict, cfg: Config, num_skills: int, obs: jax.Array) -> jax.Array:
    """Psi of the new skills that fine-tuning trains, one per new task: (..., N, K, d)."""
    d = feature_dim(cfg, num_skills)
    return _new_heads(params, cfg, d, sf_input(params, cfg, obs))


def successor_features(
    params: dict, cfg: Config, num_skills: int, obs: jax.Array, detach: jax.Array = 1.0
) -> jax.Array:
    """Psi_j(s, .) for every library skill, then every new skill if fine-tuning added some:
    (..., D [+ N], K, d)."""
    d = feature_dim(cfg, num_skills)
    x = sf_input(params, cfg, obs, detach)
    psi = SFNet(num_skills, d, cfg.hidden).apply(params["psi"], x)
    if params.get("psi_new"):
        psi = jnp.concatenate([psi, _new_heads(params, cfg, d, x)], axis=-3)
    return psi


def new_skills_from(psi_params: dict, num_skills: int, num_new: int, d: int) -> dict:
    """Psi parameters of ``num_new`` new skills, each a copy of library skill 0 (body and head).

    Acting by GPI over the library and these copies starts exactly as GPI over the library (a
    copy's values are already in the max), which is the jump-start; any library skill would do.
    Works with leading (seed) axes.
    """
    def first_head(x):
        heads = x.reshape(*x.shape[:-1], num_skills, K * d)[..., :1, :]
        return jnp.repeat(heads, num_new, axis=-2).reshape(*x.shape[:-1], num_new * K * d)

    out = psi_params["params"]["MLP_0"]["Dense_2"]
    mlp = {**psi_params["params"]["MLP_0"], "Dense_2": jax.tree.map(first_head, out)}
    return {"params": {"MLP_0": mlp}}


def gpi_values(psi: jax.Array, w: jax.Array, skill_mask: jax.Array) -> jax.Array:
    """Q(s, a) = max over allowed skills j of Psi_j(s, a)^T w: (..., K).

    psi: (..., D, K, d); w: (..., d); skill_mask: (..., D), True where the skill may be used.
    A library skill uses only itself (an identity mask); transfer uses every skill (GPI).
    """
    q = jnp.einsum("...jkd,...d->...jk", psi, w)
    q = jnp.where(skill_mask[..., None], q, -jnp.inf)
    return q.max(axis=-2)
