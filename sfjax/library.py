"""The library phase: train the skill library of every agent and seed, store it, plot it."""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import numpy as np

from sfjax import checkpoints, config, metrics, plots, runner
from sfjax import tasks as tasks_lib
from sfjax.train import identity_mask, make_train


def train_agents(cfg: config.Config, agents: list[str], seeds: int, library: tasks_lib.Task,
                 family: tasks_lib.Task, skill_mask, params: dict | None = None,
                 desc: str = "", progress: bool = True, state_dir: pathlib.Path | None = None
                 ) -> tuple[dict, dict]:
    """Train ``agents`` (grouped into one compiled program per feature kind) on ``family``.

    params, if given, maps agent -> params with a leading seed axis. With ``state_dir``, each
    group's whole training state is checkpointed there after every chunk, and a run that finds
    checkpoints there resumes from them. Returns ({agent: final params (seeds, ...)}, {agent: metrics}).
    """
    out_params, out_metrics = {}, {}
    for features, names in config.agent_group(agents, cfg.d).items():
        cfg_g = dataclasses.replace(cfg, features=features)
        phase = make_train(cfg_g, library, family, skill_mask)
        weights = runner.stack_weights([config.loss_weights(n) for n in names])
        start = None if params is None else jax.tree.map(lambda *xs: np.stack(xs), *[params[n] for n in names])
        ckpt = None
        if state_dir is not None:
            meta = {"config": dataclasses.asdict(cfg_g), "agents": names, "seeds": seeds,
                    "family": checkpoints.task_to_json(family), "skills": checkpoints.task_to_json(library)}
            ckpt = checkpoints.RunCheckpoints(state_dir / features, meta)
        try:
            state, m = runner.run_phase(phase, cfg_g, weights, runner.seed_keys(seeds, len(names)), start,
                                        desc=f"{desc} [{', '.join(names)}]", progress=progress,
                                        checkpoints=ckpt, names=names)
        finally:
            if ckpt is not None:
                ckpt.close()
        for v, name in enumerate(names):
            out_params[name] = jax.tree.map(lambda x: np.asarray(x[v]), state.params)
            out_metrics[name] = {k: (val[v] if isinstance(val, np.ndarray) and val.ndim >= 2 else val)
                                 for k, val in m.items()}
    return out_params, out_metrics


def run_library(cfg: config.Config, agents: list[str], seeds: int, run_dir: pathlib.Path,
                progress: bool = True) -> dict:
    """Resumes from run_dir/state when a killed run left checkpoints there."""
    library = tasks_lib.family("library")
    params, by_agent = train_agents(cfg, agents, seeds, library, library,
                                    identity_mask(tasks_lib.num_tasks(library)), desc="library",
                                    progress=progress, state_dir=run_dir / "state")
    run_dir.mkdir(parents=True, exist_ok=True)
    checkpoints.save_library(run_dir / "library", params, cfg, "library", library, seeds)
    names = [f"library{j}" for j in range(tasks_lib.num_tasks(library))]
    metrics.write_json(run_dir / "metrics.json", by_agent)
    metrics.write_eval_csv(run_dir / "eval.csv", by_agent, names)
    plots.plot_curves(by_agent, f"Skill library (d = {cfg.d})", run_dir / "library.png")
    return by_agent
