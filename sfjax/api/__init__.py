"""sfjax from Python (notebooks, scripts): train a library, transfer it, read the returns, watch it.

    from sfjax import api, tasks
    library = api.train_library(["representation"], seeds=2, steps=3_000, out="runs/api")
    new_tasks = tasks.stack([tasks.goal_task(0.1, 0.08), tasks.speed_task(1.0, 1.0)])
    result = api.transfer(library, new_tasks, steps=2_000)
    print(result.returns())  # {agent: final greedy return per task, mean over seeds}
    api.show(library, "runs/api/transfer.gif", transfer=result)

The command line (``python -m sfjax.run``) is a layer over the same functions; configs are
checked by ``sfjax.config.Config``, tasks by ``sfjax.tasks``, both raising ValueError.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.api import inputs, task_inputs
from sfjax.config import AgentId
from sfjax.envs import reacher
from sfjax.envs.base import Env
from sfjax.storage import rundir, stored
from sfjax.storage.metrics import AgentMetrics
from sfjax.storage.stored import Library, TransferAgents
from sfjax.views import show as show_lib


@dataclasses.dataclass
class TransferResult:
    stored: TransferAgents  # the transferred agents: w' as each agent's "w", on the transfer's tasks
    metrics: dict[AgentId, AgentMetrics]  # eval_return (seeds, evaluations, tasks), ... of every agent

    def returns(self) -> dict[str, np.ndarray]:
        """Each agent's final greedy return per task, averaged over seeds, by display name."""
        return {a.name: m.final_return.mean(0) for a, m in self.metrics.items()}


def load_library(path: str | pathlib.Path, env: Env = reacher.ENV) -> Library:
    """A stored library from its run folder (``runs/library-d32``) or its ``library/`` folder, its
    skills acting in ``env`` (the Reacher unless told)."""
    path = pathlib.Path(path)
    return stored.load_library(path, env) if (path / "meta").is_dir() else stored.run_library(path, env)


def train_library(agents: list[str] | str = "all", seeds: int | None = None, steps: int | None = None, d: int = 32,
                  out: str | pathlib.Path = "runs", progress: bool | str = True, force: bool = False,
                  resume: bool = False, preset: str = "quick", env: Env = reacher.ENV, **fields) -> Library:
    """Train the library of ``agents`` (names of sfjax.config.AGENTS, or "all") into
    ``out/library-d<d>`` and return it loaded. As on the command line, an existing run folder needs
    ``resume`` (continue a killed run with the same arguments) or ``force`` (start again); a
    ValueError with the command line's message otherwise. ``env``: where the skills learn (the Reacher).
    ``seeds`` and ``steps`` default to the ``preset``'s (``sfjax.config.PRESETS``, as on the command
    line); ``fields``: any other Config field, say hidden=128 (the preset's by default)."""
    from sfjax.phases.library import library_settings, run_library

    names = inputs.agent_names(agents if isinstance(agents, str) else ",".join(agents))
    for name in fields:  # the checks of the command line's --set
        inputs.settable(name)
    cfg = inputs.library_config(preset, d, steps, fields, env.episode_length)
    seeds = inputs.count("seeds", config.PRESETS[preset].seeds if seeds is None else seeds)
    run_dir = pathlib.Path(out) / rundir.run_name(d)
    rundir.claim(run_dir, "library", library_settings(cfg, names, seeds, 0), force, resume)
    try:
        run_library(cfg, names, seeds, run_dir, env, progress=progress)
    finally:
        rundir.unlock(run_dir)
    return load_library(run_dir, env)


def transfer(library: Library, new_tasks: tasks_lib.Task, steps: int = 5_000, finetune: bool = False,
             baselines: bool = False, progress: bool | str = True, **fields) -> TransferResult:
    """GPI transfer of every agent of ``library`` to ``new_tasks`` (a family: sfjax.tasks.stack),
    only w' learnt (and, with ``finetune``, one new skill per task). ``baselines`` adds the
    learner from scratch, the reward-prediction errors and the best single skill's returns.
    ``fields``: Config fields of every transferring agent, say batch_size=64."""
    from sfjax.phases.transfer import Spec, train_transfers

    steps = inputs.transfer_steps(steps)
    task_inputs.check_reach(new_tasks, library.env, "new_tasks")
    inputs.transfer_overrides(library.configs.values(), fields, "")  # the command line's checks of --set
    spec = Spec("", library, new_tasks, dict(steps=steps, finetune=finetune, scratch=baselines, overrides=fields))
    result, = train_transfers([spec], progress, measured=baselines)
    names = [f"custom{i}" for i in range(tasks_lib.num_tasks(new_tasks))]
    return TransferResult(result.as_stored(library, tasks_lib.TaskSet("custom", new_tasks, names)), result.metrics)


def sweep(grid: dict[str, list], agents: list[str] | str = "representation,reward", seeds: int | None = None,
          steps: int | None = None, transfer: str | None = None, out: str | pathlib.Path = "runs", preset: str = "quick",
          progress: bool | str = True, force: bool = False, resume: bool = False, env: Env = reacher.ENV) -> list[dict]:
    """Every cell of ``grid`` ({Config field: [values]}, every combination) for every agent and
    seed, in one program, into ``out/sweep-<fields>``; with ``transfer`` ("goal" or "speed") each
    cell's library then transfers to that family. Checked as the command line's ``sweep`` is.
    Returns sweep.csv's rows: each cell's values, agent, final returns with 95% CIs and per seed."""
    from sfjax.phases import sweep as sweep_lib

    names = inputs.agent_names(agents if isinstance(agents, str) else ",".join(agents))
    grid = inputs.sweep_grid([f"{field}={','.join(map(str, values))}" for field, values in grid.items()])
    base, seeds, family, settings = sweep_lib.plan(preset, names, grid, steps, seeds, transfer, env.episode_length)
    run_dir = pathlib.Path(out) / rundir.sweep_name(list(grid), transfer)
    rundir.claim(run_dir, "sweep", settings, force, resume)
    try:
        return sweep_lib.run_sweep(base, names, grid, seeds, run_dir, env, family, config.PRESETS[preset].transfer_steps,
                                   progress=progress)
    finally:
        rundir.unlock(run_dir)


def show(library: Library, out: str | pathlib.Path, transfer: TransferResult | None = None,
         agents: list[str] | None = None, seed: int = 0) -> dict:
    """Greedy episodes as an animated GIF at ``out``: the library's skills on their own tasks, or
    with ``transfer`` its agents on its tasks by GPI. Returns {"frames", "panels", "size"}."""
    return show_lib.show(library if transfer is None else transfer.stored, pathlib.Path(out), agents, seed)


__all__ = ["AgentId", "AgentMetrics", "Library", "TransferAgents", "TransferResult", "load_library", "show", "sweep",
           "train_library", "transfer"]
