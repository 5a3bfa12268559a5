"""Run phases from Python: compiled chunks vmapped over (variant, seed), a progress bar between.

``jax.jit(jax.vmap(jax.vmap(run_chunk)))`` puts every seed of every variant that shares one
compiled program on the same batch axis; ``run_phase`` only loops over chunks, and
``train_agents`` (the driver every phase uses) groups named agents by config into such programs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import pathlib
import signal
import threading
import time
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm.auto import tqdm

from sfjax import config
from sfjax.checkpoints import RunCheckpoints, task_to_json
from sfjax.config import Config, LossWeights
from sfjax.train import ChunkMetrics, Phase, TrainState


def stack_weights(weights: Sequence[LossWeights]) -> LossWeights:
    return jax.tree.map(lambda *xs: jnp.asarray(xs, jnp.float32), *weights)


def seed_sharding(seeds: int) -> NamedSharding | None:
    """Shard the seed axis (axis 1 of (variants, seeds, ...)) over every device JAX sees.

    Seeds are independent, so the sharded program needs no communication and computes what one
    device would. With one device, or seeds not divisible by the device count, None (one device).
    """
    devices = jax.devices()
    if len(devices) == 1 or seeds % len(devices):
        return None
    return NamedSharding(Mesh(np.array(devices), ("seed",)), PartitionSpec(None, "seed"))


def seed_keys(seeds: int, variants: int, base_seed: int = 0) -> jax.Array:
    """Seed s of every variant gets the same key, so variants differ only by their weights."""
    keys = jax.random.split(jax.random.key(base_seed), seeds)
    return jnp.broadcast_to(keys, (variants, *keys.shape))


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived; the state was saved at the end of the chunk in flight."""


class NumericalError(Exception):
    """A NaN or Inf in the losses or parameters; the last good checkpoint is kept."""


@contextlib.contextmanager
def stop_requests():
    """Turn SIGINT and SIGTERM into a flag read between chunks (the main thread only)."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    old = {sig: signal.signal(sig, lambda signum, _: received.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def check_finite(metrics: ChunkMetrics, params: dict, step: int, names: Sequence[str]) -> None:
    for what, tree in (("loss", metrics.losses), ("parameter", params)):
        bad = np.zeros(metrics.losses.shape[:2], bool)
        for leaf in jax.tree.leaves(tree):
            leaf = np.asarray(leaf)
            bad |= ~np.isfinite(leaf).reshape(*leaf.shape[:2], -1).all(-1)
        if bad.any():
            v, s = map(int, np.argwhere(bad)[0])
            raise NumericalError(f"non-finite {what} by step {step} in seed {s} of {names[v]}; the last good "
                                 "checkpoint is kept; start again with --force or a changed config "
                                 "(--resume would meet the same values)")


def vmapped(phase: Phase):
    """(init, run_chunk) of ``phase``, vmapped over (variant, seed) and jitted; a chunk's loss
    weights vary by variant only, and its input state is donated."""
    init = jax.jit(jax.vmap(jax.vmap(phase.init)))
    chunk = jax.jit(jax.vmap(jax.vmap(phase.run_chunk, in_axes=(0, None)), in_axes=(0, 0)), donate_argnums=0)
    return init, chunk


def run_phase(
    phase: Phase,
    weights: LossWeights,
    keys: jax.Array,
    params: dict | None = None,
    desc: str = "train",
    progress: bool = True,
    checkpoints: RunCheckpoints | None = None,
    names: Sequence[str] = (),
) -> tuple[TrainState, dict]:
    """Run the phase's cfg.steps steps for typed PRNG keys of shape (variants, seeds).

    params, if given, has leading axes (variants, seeds). With ``checkpoints`` the whole state
    is saved after every chunk and a run resumes from the latest one. Returns the final state
    and the metrics as numpy arrays with leading axes (variants, seeds).
    """
    cfg = phase.agent.cfg
    variants, seeds = keys.shape[:2]
    names = list(names) or [f"variant {v}" for v in range(variants)]
    sharding = seed_sharding(seeds)
    if sharding is not None:
        keys, params = jax.device_put((keys, params), sharding)
    init, chunk = vmapped(phase)
    state = init(keys) if params is None else init(keys, params)
    n_chunks = cfg.steps // cfg.eval_every
    shapes = jax.eval_shape(chunk, state, weights)[1]
    history = jax.tree.map(lambda x: np.zeros((n_chunks, *x.shape), x.dtype), shapes)
    first = 0
    if checkpoints is not None and checkpoints.latest_chunk() is not None:
        first = checkpoints.latest_chunk()
        state, history = checkpoints.restore(first, state, history)
        history = jax.tree.map(np.asarray, history)
    agents = variants * seeds
    bar = tqdm(total=cfg.steps, initial=first * cfg.eval_every, desc=desc, unit="step",
               disable=not progress, dynamic_ncols=True)
    start = time.perf_counter()
    compile_s = 0.0
    with stop_requests() as stop:
        for i in range(first, n_chunks):
            t0 = time.perf_counter()
            state, metrics = chunk(state, weights)
            metrics = jax.device_get(metrics)
            if i == first:
                compile_s = time.perf_counter() - t0  # the first call compiles, then runs one chunk
            done = (i + 1) * cfg.eval_every
            check_finite(metrics, state.params, done, names)
            for store, new in zip(history, metrics):
                store[i] = new
            if checkpoints is not None:
                checkpoints.save(i + 1, state, history)
            bar.update(cfg.eval_every)
            bar.set_postfix(
                agent_steps_s=f"{agents * (done - first * cfg.eval_every) / (time.perf_counter() - start):,.0f}",
                eval=f"{float(np.mean(metrics.eval_return[:, :, 0])):.1f}",
            )
            if stop and i + 1 < n_chunks:
                bar.close()
                saved = "saved" if checkpoints is not None else "not saved (no checkpoints)"
                raise Interrupted(f"stopped by signal {stop[0]} at step {done}; state {saved}")
    bar.close()
    wall = time.perf_counter() - start
    seq = lambda x: np.moveaxis(x, 0, 2)  # (chunks, V, S, ...) -> (V, S, chunks, ...)
    merge = lambda x: seq(x).reshape(*x.shape[1:3], -1, *x.shape[4:])
    out = {
        "episode_return": merge(history.episode_return),
        "episode_task": merge(history.episode_task),
        "losses": merge(history.losses),
        "eval_return": seq(history.eval_return[:, :, :, 0]),
        "random_return": seq(history.eval_return[:, :, :, 1]),
        "eval_steps": np.arange(1, n_chunks + 1) * cfg.eval_every,
        "wall_s": wall,
        "first_chunk_s": compile_s,
        "agent_steps_per_s": agents * (n_chunks - first) * cfg.eval_every / max(wall, 1e-9),
    }
    return state, out


def train_agents(configs: dict[str, Config], seeds: int, make_phase: Callable[[Config], Phase],
                 params: dict | None = None, desc: str = "", progress: bool = True,
                 state_dir: pathlib.Path | None = None) -> tuple[dict, dict]:
    """Train named agents, each with its config, agents of equal configs in one compiled program
    (their loss weights on the vmapped variant axis).

    params, if given, maps agent -> params with a leading seed axis. With ``state_dir``, each
    program's whole training state is checkpointed under state_dir/<feature kind> after every
    chunk, and a run that finds checkpoints there resumes from them.
    Returns ({agent: final params (seeds, ...)}, {agent: metrics}).
    """
    groups: dict[Config, list[str]] = {}
    for name, cfg in configs.items():
        groups.setdefault(cfg, []).append(name)
    out_params, out_metrics = {}, {}
    for cfg, names in groups.items():
        phase = make_phase(cfg)
        weights = stack_weights([config.loss_weights(n) for n in names])
        start = None if params is None else jax.tree.map(lambda *xs: np.stack(xs), *[params[n] for n in names])
        ckpt = None
        if state_dir is not None:
            meta = {"config": dataclasses.asdict(cfg), "agents": names, "seeds": seeds,
                    "family": task_to_json(phase.family), "skills": task_to_json(phase.agent.library)}
            ckpt = RunCheckpoints(state_dir / cfg.features, meta)
        try:
            state, m = run_phase(phase, weights, seed_keys(seeds, len(names)), start,
                                 desc=f"{desc} [{', '.join(names)}]", progress=progress, checkpoints=ckpt, names=names)
        finally:
            if ckpt is not None:
                ckpt.close()
        for v, name in enumerate(names):
            out_params[name] = jax.tree.map(lambda x: np.asarray(x[v]), state.params)
            out_metrics[name] = {k: (val[v] if isinstance(val, np.ndarray) and val.ndim >= 2 else val)
                                 for k, val in m.items()}
    return out_params, out_metrics
