"""Run a phase from Python: compiled chunks vmapped over (variant, seed), a progress bar between.

``jax.jit(jax.vmap(jax.vmap(run_chunk)))`` puts every seed of every variant that shares one
compiled program on the same batch axis; the driver only loops over chunks.
"""

from __future__ import annotations

import time
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from sfjax.config import Config, LossWeights
from sfjax.train import ChunkMetrics, Phase, TrainState


def stack_weights(weights: Sequence[LossWeights]) -> LossWeights:
    return jax.tree.map(lambda *xs: jnp.asarray(xs, jnp.float32), *weights)


def seed_keys(seeds: int, variants: int, base_seed: int = 0) -> jax.Array:
    """Seed s of every variant gets the same key, so variants differ only by their weights."""
    keys = jax.random.split(jax.random.PRNGKey(base_seed), seeds)
    return jnp.broadcast_to(keys, (variants, *keys.shape))


def run_phase(
    phase: Phase,
    cfg: Config,
    weights: LossWeights,
    keys: jax.Array,
    params: dict | None = None,
    desc: str = "train",
    progress: bool = True,
) -> tuple[TrainState, dict]:
    """Run cfg.steps steps for keys of shape (variants, seeds, 2).

    params, if given, has leading axes (variants, seeds). Returns the final state and the
    metrics as numpy arrays with leading axes (variants, seeds).
    """
    variants, seeds = keys.shape[:2]
    init = jax.jit(jax.vmap(jax.vmap(phase.init)))
    state = init(keys) if params is None else init(keys, params)
    chunk = jax.jit(jax.vmap(jax.vmap(phase.run_chunk, in_axes=(0, None)), in_axes=(0, 0)), donate_argnums=0)
    agents = variants * seeds
    chunks: list[ChunkMetrics] = []
    bar = tqdm(total=cfg.steps, desc=desc, unit="step", disable=not progress, dynamic_ncols=True)
    start = time.perf_counter()
    compile_s = 0.0
    for i in range(cfg.steps // cfg.eval_every):
        t0 = time.perf_counter()
        state, metrics = chunk(state, weights)
        metrics = jax.device_get(metrics)
        if i == 0:
            compile_s = time.perf_counter() - t0  # the first call compiles, then runs one chunk
        chunks.append(metrics)
        bar.update(cfg.eval_every)
        done = (i + 1) * cfg.eval_every
        bar.set_postfix(
            agent_steps_s=f"{agents * done / (time.perf_counter() - start):,.0f}",
            eval=f"{float(np.mean(metrics.eval_return[:, :, 0])):.1f}",
        )
    bar.close()
    wall = time.perf_counter() - start
    out = {
        "episode_return": np.concatenate([c.episode_return for c in chunks], axis=2),
        "episode_task": np.concatenate([c.episode_task for c in chunks], axis=2),
        "losses": np.concatenate([c.losses for c in chunks], axis=2),
        "eval_return": np.stack([c.eval_return[:, :, 0] for c in chunks], axis=2),
        "random_return": np.stack([c.eval_return[:, :, 1] for c in chunks], axis=2),
        "eval_steps": np.arange(1, len(chunks) + 1) * cfg.eval_every,
        "wall_s": wall,
        "first_chunk_s": compile_s,
        "agent_steps_per_s": agents * cfg.steps / wall,
    }
    return state, out
