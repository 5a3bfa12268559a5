"""The library phase: train the skill library of every agent and seed, store it, plot it."""

from __future__ import annotations

import functools
import pathlib

from sfjax import checkpoints, config, metrics, plots, runner
from sfjax import tasks as tasks_lib
from sfjax.envs import reacher
from sfjax.train import identity_mask, make_train


def run_library(cfg: config.Config, agents: list[str], seeds: int, run_dir: pathlib.Path,
                progress: bool = True, command: list[str] | None = None) -> dict:
    """Resumes from run_dir/state when a killed run left checkpoints there. ``command``: the
    command-line arguments, recorded in metrics.json."""
    library = tasks_lib.named_family("library")
    configs = config.agent_configs(cfg, agents)
    make_phase = functools.partial(make_train, env=reacher.ENV, library=library.tasks, family=library.tasks,
                                   skill_mask=identity_mask(len(library.names)))
    params, by_agent = runner.train_agents(configs, seeds, make_phase, desc="library", progress=progress,
                                           state_dir=run_dir / "state")
    run_dir.mkdir(parents=True, exist_ok=True)
    checkpoints.save_library(run_dir / "library", checkpoints.Library(params, configs, seeds, library.name, library.tasks))
    metrics.write_json(run_dir / "metrics.json", {"provenance": metrics.provenance(command, configs), **by_agent})
    metrics.write_eval_csv(run_dir / "eval.csv", by_agent, library.names)
    plots.plot_curves(by_agent, f"Skill library (d = {cfg.d})", run_dir / "library.png")
    return by_agent
