"""The Python side of the loop: call a program's compiled chunks (``sfjax.loop.compiled``) one
after another, checkpoint and report between them. ``run_phase`` loops over the chunks;
``train_groups`` (the driver every phase uses) names what it returns by agent.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import pathlib
import sys
import time
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from sfjax import tasks as tasks_lib
from sfjax.config import AgentId
from sfjax.loop import compile_time, device, seeding
from sfjax.loop import progress as progress_lib
from sfjax.loop import compiled
from sfjax.loop.compiled import Group
from sfjax.loop.phase import ChunkMetrics, Trace, TrainState
from sfjax.storage import signals
from sfjax.storage import metrics as metrics_lib
from sfjax.storage.checkpoints import RunCheckpoints
from sfjax.storage.live_curves import LiveCurves, period_values


def train_keys(seeds: int, variants: int, first: int = 0) -> jax.Array:
    """Training keys of seeds first, ..., first + seeds - 1 (``sfjax.loop.seeding``); seed s of every
    variant gets the same key, so variants differ only by their weights."""
    keys = seeding.seed_keys(seeding.TRAIN, first, seeds)
    return jnp.broadcast_to(keys, (variants, *keys.shape))


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived; the state was saved at the end of the chunk in flight."""


class NumericalError(Exception):
    """A NaN or Inf in the losses or parameters; the last good checkpoint is kept."""


def check_finite(metrics: ChunkMetrics, params: dict, step: int, names: Sequence) -> None:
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


def run_phase(
    groups: Sequence[Group],
    keys: Sequence[jax.Array],
    desc: str = "train",
    progress: bool | str | tqdm = True,
    checkpoints: RunCheckpoints | None = None,
    curves: LiveCurves | None = None,
) -> tuple[tuple[TrainState, ...], list[dict]]:
    """Run the groups' cfg.steps steps in one program, group g with typed PRNG keys keys[g] of
    shape (variants, seeds) (every group the same seeds).

    With ``checkpoints`` the whole state is saved after every chunk and a run resumes from the
    latest one. ``progress``: a display of its own (a mode of sfjax.loop.progress: "bar" or True,
    "lines", "off" or False), or a caller's display that this phase advances by its steps.
    ``curves``: where each evaluation period's returns and losses go as the run trains.
    Returns the final states, each group's metrics (``metrics.AgentMetrics`` of each variant), and
    each group's Trace of its final evaluation (None where this call ran no chunk). The timing's
    compile_s is this process's time compiling (or loading from the cache) the phase's programs.
    """
    with compile_time.measured() as compiling:  # this process's compiles, from the init on
        return _run_phase(groups, keys, desc, progress, checkpoints, curves, compiling)


def _run_phase(groups, keys, desc, progress, checkpoints, curves, compiling: compile_time.CompileTime):
    shared = progress_lib.is_shared(progress)  # a caller's display over several phases (the protocol's)
    if not shared:
        progress_lib.mode(progress)  # a bad mode fails before anything compiles
    cfg = groups[0].phase.agent.cfg
    if any(g.phase.agent.cfg.steps != cfg.steps for g in groups):
        raise ValueError("groups of one program need the same number of steps")
    seeds = keys[0].shape[1]
    device.full_float32_matmuls()
    sharding = device.seed_sharding(seeds)
    starts = [(k, g.params) if sharding is None else jax.device_put((k, g.params), sharding) for g, k in zip(groups, keys)]
    phases = tuple(g.phase for g in groups)
    state = compiled.init(phases, *zip(*starts), tuple(g.families for g in groups), tuple(g.dynamics for g in groups))
    weights = tuple(g.weights for g in groups)
    program = compiled.chunk_of(phases)
    chunk = functools.partial(program, phases)
    n_chunks = cfg.steps // cfg.eval_every
    shapes = [m._replace(trace=None) for m in program.trace(phases, state, weights).out_info[1]]  # traces: the last only
    history = jax.tree.map(lambda x: np.zeros((n_chunks, *x.shape), x.dtype), shapes)
    first, resumed, before = 0, None, {}
    if checkpoints is not None and checkpoints.latest_chunk() is not None:
        first, state, history, written = checkpoints.restore_latest(state, history)
        history = jax.tree.map(np.asarray, history)
        resumed = _resumed(first * cfg.eval_every, written)
        before = written.get("timing", {})  # the wall time of the chunks trained before, by earlier runs
        resumed["earlier_s"] = before.get("wall_s", 0.0)
        if curves is not None:
            curves.resumed_at = first * cfg.eval_every
    agents = sum(len(g.agents) for g in groups) * seeds
    bar = progress if shared else progress_lib.display(progress, total=cfg.steps, initial=first * cfg.eval_every,
                                                       desc=desc, unit="step")
    if shared:
        bar.update(first * cfg.eval_every)
    start = time.perf_counter()
    compile_s = before.get("first_chunk_s", 0.0)

    def so_far(done: int) -> dict:  # the run's timing after step ``done``, this process's rate
        elapsed = time.perf_counter() - start
        return {"wall_s": before.get("wall_s", 0.0) + elapsed, "first_chunk_s": compile_s,
                "agent_steps_per_s": agents * (done - first * cfg.eval_every) / max(elapsed, 1e-9), "resumed": resumed,
                **compiling.as_json()}
    traces = [None] * len(groups)  # the final evaluation's, if this call runs it
    with signals.chunk_loop() as stop:
        if first:
            stop.saved = f"the checkpoint of step {first * cfg.eval_every} under {checkpoints.path} is kept"
        for i in range(first, n_chunks):
            stop.chunk()
            with progress_lib.compiling(bar) if i == first else contextlib.nullcontext():
                state, metrics = chunk(state, weights)  # the first call compiles (or loads from the cache)
            traces = [m.trace for m in metrics]  # kept on the device: only the last one is fetched
            metrics = jax.device_get([m._replace(trace=None) for m in metrics])
            stop.chunk_done()  # from now on a stop waits for the chunk in flight
            if i == 0:
                compile_s = time.perf_counter() - start  # the compile (or its pick-up), then one chunk
            done = (i + 1) * cfg.eval_every
            for g, ts, m in zip(groups, state, metrics):
                check_finite(m, ts.params, done, g.agents)
            jax.tree.map(lambda store, new: store.__setitem__(i, new), history, metrics)
            if curves is not None:
                curves.write(done, {k: v for g, m in zip(groups, metrics) for k, v in period_values(g.agents, m).items()})
            last = so_far(done)
            if checkpoints is not None:
                checkpoints.save(i + 1, state, history, last)
                stop.saved = (f"the newest complete checkpoint under {checkpoints.path} is kept (step {done}, "
                              "or the one before while its write finishes)")
            bar.set_postfix(
                agent_steps_s=f"{agents * (done - first * cfg.eval_every) / (time.perf_counter() - start):,.0f}",
                eval=f"{np.mean([float(np.mean(m.eval_return[:, :, 0])) for m in metrics]):.1f}", refresh=False,
            )
            bar.update(cfg.eval_every)  # shows the postfix too
            if stop.requested:  # the last chunk too: the outputs are then written by --resume
                if not shared:
                    bar.close()
                saved = "saved" if checkpoints is not None else "not saved (no checkpoints)"
                raise Interrupted(f"stopped by {signals.name(stop.requested[0])} at step {done}; "
                                  f"state {saved}")
    if not shared:
        bar.close()
    traces = jax.device_get(traces)
    # the whole run's: a resume adds its own time to the earlier runs' (a finished run's stays as it was)
    timing = metrics_lib.Timing(**(last if first < n_chunks else
                                   {"wall_s": 0.0, "first_chunk_s": 0.0, "agent_steps_per_s": 0.0, **before}))
    return state, [[_as_metrics(h, v, cfg.eval_every, timing) for v in range(len(g.agents))]
                   for g, h in zip(groups, history)], traces


def _resumed(step: int, written: dict) -> dict:
    """Where a run resumed and what wrote the checkpoint it resumed from (recorded in its metrics),
    with a warning where the host differs (bit for bit holds on one machine kind and core count)."""
    here = metrics_lib.host()
    there = written.get("host", {})
    if there and there != here:
        print(f"sfjax: warning: resuming on {here['cpus']} x {here['cpu_model']} a checkpoint written on "
              f"{there.get('cpus')} x {there.get('cpu_model')}: the run will not equal an uninterrupted one bit "
              "for bit", file=sys.stderr, flush=True)
    return {"step": step, "written_by": {**written.get("code", {}), **there}}


def _as_metrics(history: ChunkMetrics, variant: int, eval_every: int, timing: metrics_lib.Timing) -> metrics_lib.AgentMetrics:
    """One variant's metrics from a group's history (chunks, variants, seeds, ...)."""
    seq = lambda x: np.moveaxis(x[:, variant], 0, 1)  # (chunks, S, ...) -> (S, chunks, ...)
    merge = lambda x: seq(x).reshape(x.shape[2], -1, *x.shape[4:])  # the chunks' episodes as one axis
    return metrics_lib.AgentMetrics(
        episode_return=merge(history.episode_return), episode_task=merge(history.episode_task),
        losses=merge(history.losses), eval_return=seq(history.eval_return[:, :, :, 0]),
        random_return=seq(history.eval_return[:, :, :, 1]),
        eval_steps=np.arange(1, history.eval_return.shape[0] + 1) * eval_every, timing=timing)


class Trained(NamedTuple):
    """A program's outputs by agent (``config.AgentId``): final params (seeds, ...), metrics
    (``metrics.AgentMetrics``), and the Trace of seed 0's final greedy episodes (for ``show``) of
    the agents this run traced."""

    params: dict[AgentId, dict]
    metrics: dict[AgentId, metrics_lib.AgentMetrics]
    traces: dict[AgentId, Trace]
    stacked: tuple[dict, ...] = ()  # each group's final params as the program holds them: (variants, seeds, ...)

    def of_run(self, run: str = "") -> Trained:
        """The agents of one run of the program."""
        pick = lambda tree: {a: v for a, v in tree.items() if a.run == run}
        return Trained(pick(self.params), pick(self.metrics), pick(self.traces))


def train_groups(groups: Sequence[Group], seeds: int, desc: str = "", progress: bool | str | tqdm = True,
                 state_dir: pathlib.Path | None = None, first_seed: int = 0, any_code: bool = False,
                 curves: LiveCurves | None = None) -> Trained:
    """Train every group in one compiled program, seed s of every agent from the same key; the
    seeds are first_seed, ..., first_seed + seeds - 1.

    With ``state_dir``, the program's whole training state is checkpointed there after every
    chunk, and a run that finds checkpoints there resumes from them (written by other code only
    with ``any_code``); ``curves`` (``storage.live_curves``) get every evaluation period's numbers.
    Returns the params, metrics (the timings shared) and traces by agent.
    """
    ckpt = None
    if state_dir is not None:
        meta = {"seeds": seeds, "first_seed": first_seed, "groups": [
            {"config": dataclasses.asdict(g.phase.agent.cfg), "agents": [str(a) for a in g.agents],
             "families": tasks_lib.to_json(g.families), "skills": tasks_lib.to_json(g.phase.agent.library),
             **({} if g.dynamics is None else {"dynamics": [np.asarray(x).tolist() for x in jax.tree.leaves(g.dynamics)]})}
            for g in groups]}
        ckpt = RunCheckpoints(state_dir, meta, any_code)
    try:
        states, ms, traces = run_phase(groups, [train_keys(seeds, len(g.agents), first_seed) for g in groups], desc=desc,
                                       progress=progress, checkpoints=ckpt, curves=curves)
    finally:
        if ckpt is not None:
            ckpt.close()
    out = Trained({}, {}, {}, tuple(jax.device_get(state.params) for state in states))
    for g, stacked, m, trace in zip(groups, out.stacked, ms, traces):
        for v, (agent, agent_metrics) in enumerate(zip(g.agents, m)):
            out.params[agent] = jax.tree.map(lambda x: x[v], stacked)
            out.metrics[agent] = agent_metrics
            if trace is not None:
                out.traces[agent] = jax.tree.map(lambda x: x[v], trace)
    return out
