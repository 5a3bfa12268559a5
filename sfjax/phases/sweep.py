"""Sweeps: every cell of a grid of Config values, every agent and seed, in one compiled program.

A grid is {field: [values]}, of Config fields and arm fields (``arms``: the arm's edits,
``sfjax.envs.arm_models.EDITS``); its cells are the Cartesian product, each one a run of the
program (``config.AgentId.run``): cells that differ by loss weights and arms alone are variants of
one group, their arms data on the vmapped axis (``Env.dynamics``), the others groups of their own,
and all of them step in lockstep (``sfjax.loop.compiled``). A cell's configs are each agent's with
the cell's values set over it, its env the sweep's with the cell's arm edits over it. With
``family``, every cell's library then transfers to that family's tasks on its own arm, all cells
in one more program. The run folder
holds a folder per cell (as ``library`` and ``transfer`` write them), sweep.csv and a plot per
swept field (a heat map of each agent where two are swept).
"""

from __future__ import annotations

import dataclasses
import itertools
import pathlib
import sys

import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import AgentId
from sfjax.envs.base import Env
from sfjax.loop import driver
from sfjax.loop import compiled
from sfjax.phases.library import library_phase, write_library
from sfjax.phases.transfer import Spec, train_transfers, write_transfer
from sfjax.storage import files, layout, metrics, rundir, stored
from sfjax.storage.live_curves import LiveCurves
from sfjax.views import plots



def cells(grid: dict[str, list]) -> list[dict]:
    """The grid's cells, the first field varying slowest."""
    return [dict(zip(grid, values)) for values in itertools.product(*grid.values())]


def cell_configs(base: config.Config, agents: list[str], grid: dict[str, list],
                 arms: dict[str, list] | None = None) -> dict[AgentId, config.Config]:
    """Every (cell, agent)'s library config: the agent's (``config.agent_configs``), the cell's Config
    values over it. Config checks each one, so a bad value fails here, before anything compiles."""
    by_agent = config.agent_configs(base, agents)
    return {AgentId(agent, "library", layout.cell_name(cell)):
            dataclasses.replace(cfg, **{k: v for k, v in cell.items() if k in grid})
            for cell in cells({**grid, **(arms or {})}) for agent, cfg in by_agent.items()}


def cell_envs(env: Env, grid: dict[str, list], arms: dict[str, list] | None = None) -> dict[str, Env]:
    """Every cell's env by its run name: ``env`` with the cell's arm edits over its own."""
    if not arms:
        return {layout.cell_name(cell): env for cell in cells(grid)}
    if env.edit is None or env.dynamics is None:
        raise ValueError("--arm FIELD=V1,V2,...: this env's arm is not one a sweep can vary "
                         "(an arm drawn every episode, --random-arm, or not an arm)")
    return {layout.cell_name(cell): env.edit(**{k: cell[k] for k in arms}) for cell in cells({**grid, **arms})}


def train_cells(configs: dict[AgentId, config.Config], seeds: int, run_dir: pathlib.Path, env: Env,
                envs: dict[str, Env], progress=True, command: list[str] | None = None, any_code: bool = False,
                log: str = "tensorboard") -> None:
    """Every cell's library in one program (in ``env``, each cell's agents stepping its own arm of
    ``envs`` where that is another), each written to run_dir/<cell> as ``library`` writes it."""
    arms = None if all(e is env for e in envs.values()) else lambda agent: envs[agent.run].dynamics
    groups = compiled.groups_by_config(configs, library_phase(env), dynamics=arms)
    with LiveCurves(log, {a.run: run_dir / a.run for a in configs}) as curves:
        trained = driver.train_groups(groups, seeds, desc="sweep", progress=progress,
                                      state_dir=layout.Run(run_dir).state_of("library"), any_code=any_code, curves=curves)
    for run in dict.fromkeys(a.run for a in configs):
        mine = trained.of_run(run)
        write_library(run_dir / run, envs[run], {a.agent: c for a, c in configs.items() if a.run == run}, seeds,
                      mine.params, mine.metrics, command)


def transfer_cells(envs: dict[str, Env], family: tasks_lib.TaskSet, steps: int, run_dir: pathlib.Path, env: Env,
                   progress=True, command: list[str] | None = None, any_code: bool = False, log: str = "tensorboard") -> None:
    """Every cell's library transferred to ``family`` in one program (in ``env``, each cell's agents
    stepping its own arm of ``envs`` where that is another), GPI and the learner from scratch, each
    written to run_dir/<cell>/transfer-<family> with its arm."""
    arms = any(e is not env for e in envs.values())
    libraries = {run: stored.load_library((layout.Run(run_dir) / run).library, env) for run in envs}
    specs = [Spec(run, library, family.tasks, dict(steps=steps, finetune=False), envs[run].dynamics if arms else None)
             for run, library in libraries.items()]
    folders = {run: run_dir / run / layout.cell_transfer_name(family.name) for run in envs}
    with LiveCurves(log, folders) as curves:
        results = train_transfers(specs, progress, layout.Run(run_dir).state_of("transfer"),
                                  desc=f"sweep {family.name} transfer", any_code=any_code, curves=curves)
    for spec, result in zip(specs, results):
        write_transfer(folders[spec.run], result, dataclasses.replace(spec.library, env=envs[spec.run]), family, command)


def _damaged_cells(envs: dict[str, Env], run_dir: pathlib.Path) -> list[str]:
    """The cells whose library or metrics do not read back, each named in a warning; a RunDirError
    if the library phase's checkpoint, from which they would be written again, is gone."""
    damaged = []
    for run, env in envs.items():
        try:
            stored.load_library((layout.Run(run_dir) / run).library, env)
            metrics.read_metrics((layout.Run(run_dir) / run).metrics)
        except (stored.LibraryError, rundir.RunDirError) as err:
            damaged.append(run)
            print(f"sfjax: warning: {err}", file=sys.stderr, flush=True)
    if damaged and not rundir.has_checkpoint(layout.Run(run_dir).state_of("library")):
        raise rundir.RunDirError(f"cells {', '.join(damaged)} of {run_dir} are damaged and the sweep's library "
                                 "checkpoint (state/library) is gone: restore them from a copy, or --force")
    if damaged:
        print(f"sfjax: writing cells {', '.join(damaged)} again from the sweep's library checkpoint",
              file=sys.stderr, flush=True)
    return damaged


def run_sweep(base: config.Config, agents: list[str], grid: dict[str, list], seeds: int, run_dir: pathlib.Path,
              env: Env, family: tasks_lib.TaskSet | None = None, transfer_steps: int = 0, progress=True,
              command: list[str] | None = None, any_code: bool = False, log: str = "tensorboard",
              arms: dict[str, list] | None = None) -> list[dict]:
    """Train (and transfer) every cell of ``grid`` (Config fields) and ``arms`` (arm fields), resuming
    what a killed run left (its checkpoints written by other code only with ``any_code``); write
    sweep.csv and the plots. Returns sweep.csv's rows."""
    configs, envs = cell_configs(base, agents, grid, arms), cell_envs(env, grid, arms)
    log_path = layout.Run(run_dir).sweep_log
    done = files.read_json(log_path)["done"] if log_path.exists() else []
    run_dir.mkdir(parents=True, exist_ok=True)
    if "library" in done and family is not None and "transfer" not in done and _damaged_cells(envs, run_dir):
        done.remove("library")  # the cells' libraries are written again from the phase's final checkpoint
    if "library" not in done:
        train_cells(configs, seeds, run_dir, env, envs, progress, command, any_code, log)
        done.append("library")
        files.write_json(log_path, {"done": done})
    if family is not None and "transfer" not in done:
        transfer_cells(envs, family, transfer_steps, run_dir, env, progress, command, any_code, log)
        done.append("transfer")
        files.write_json(log_path, {"done": done})
    grid = {**grid, **(arms or {})}
    rows = table(run_dir, grid, agents, family)
    write_table(layout.Run(run_dir).sweep_csv, rows)
    plot(rows, grid, agents, run_dir)
    return rows


def _per_seed_final(m: metrics.AgentMetrics) -> np.ndarray:
    return m.final_return.mean(-1)  # (seeds,): the last evaluation, averaged over tasks


def table(run_dir: pathlib.Path, grid: dict[str, list], agents: list[str], family: tasks_lib.TaskSet | None) -> list[dict]:
    """One row per (cell, agent): the cell's values, the final library return and, with a transfer,
    the final GPI return on its tasks, each mean and 95% CI over seeds, and the per-seed values."""
    rows = []
    for cell in cells(grid):
        cell_run = layout.Run(run_dir) / layout.cell_name(cell)
        lib = metrics.read_metrics(cell_run.metrics)
        moved = family and metrics.read_metrics((cell_run / layout.cell_transfer_name(family.name)).metrics)
        for agent in agents:
            row = {**cell, "agent": agent}
            parts = [("library", lib[AgentId(agent)])] + ([(family.name, moved[AgentId(agent, "gpi")])] if moved else [])
            for what, m in parts:
                per_seed = _per_seed_final(m)
                mean, half = metrics.mean_ci(per_seed)
                row.update({f"{what}_return": float(mean), f"{what}_ci95": float(half),
                            f"{what}_per_seed": [float(x) for x in per_seed]})
            rows.append(row)
    return rows


def write_table(path: pathlib.Path, rows: list[dict]) -> None:
    columns = [k for k in rows[0] if not k.endswith("_per_seed")]
    lines = [",".join(columns)] + [",".join(f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in columns)
                                   for r in rows]
    files.write_text(path, "\n".join(lines) + "\n")


def plot(rows: list[dict], grid: dict[str, list], agents: list[str], run_dir: pathlib.Path) -> None:
    """sweep_<field>.png per swept field: the final return (library, and the transfer beside it)
    against the field's value, each agent a line with its 95% CI band over seeds, other fields'
    cells averaged per seed; sweep_heatmap.png where exactly two fields are swept."""
    phases = [k.removesuffix("_per_seed") for k in rows[0] if k.endswith("_per_seed")]
    for field, values in grid.items():
        curves = {(agent, what): [np.mean([r[f"{what}_per_seed"] for r in rows if r["agent"] == agent
                                           and r[field] == v], axis=0) for v in values]
                  for agent in agents for what in phases}
        plots.plot_sweep(field, values, curves, phases, layout.Run(run_dir).plot(f"sweep_{field}"))
    if len(grid) == 2:
        (f1, v1), (f2, v2) = grid.items()
        means = {(agent, what): np.array([[np.mean(next(r[f"{what}_per_seed"] for r in rows if r["agent"] == agent
                                                        and r[f1] == a and r[f2] == b)) for b in v2] for a in v1])
                 for agent in agents for what in phases}
        plots.plot_heatmaps((f1, v1), (f2, v2), means, layout.Run(run_dir).plot("sweep_heatmap"))
