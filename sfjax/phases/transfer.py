"""Transfer by GPI: new task vectors w' on frozen phi and Psi, against a learner from scratch.

Every agent of a library transfers, all seeds and tasks in one compiled program.
The agent gets only the task index and the reward: w' is fitted to the rewards of its own
transitions (``config.TRANSFER_W_FIT``: least squares, or Adam on L_r), and it acts by
argmax_a max_j Psi_j(s, a)^T w'.
``train_transfers`` trains any number of transfers in one program and measures them
(``sfjax.phases.measure``); ``write_transfer`` writes a run folder.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import AgentId
from sfjax.envs.base import Env
from sfjax.loop import driver
from sfjax.loop import compiled
from sfjax.loop.phase import make_train, Trace
from sfjax.phases import measure
from sfjax.storage import files, layout, locks, metrics, stored
from sfjax.storage.live_curves import LiveCurves, measured_values
from sfjax.storage.stored import Library
from sfjax.views import plots



@dataclasses.dataclass
class Transferred:
    """One transfer's outputs, by agent (``config.AgentId``)."""

    params: dict[AgentId, dict]  # params (seeds, ...) of the GPI and fine-tuned agents
    configs: dict[AgentId, config.Config]  # every agent's transfer config, the learner from scratch's included
    metrics: dict[AgentId, metrics.AgentMetrics]  # every agent's, the learner from scratch's included
    traces: dict[AgentId, Trace]  # the final greedy episodes (``show.draw_final``), where traced

    def as_stored(self, library: Library, tasks: tasks_lib.TaskSet) -> stored.TransferAgents:
        """The agents as a transfer run folder stores them, by display name."""
        names = lambda tree: {a.name: v for a, v in tree.items()}
        return stored.TransferAgents(names(self.params), names(self.configs), tasks.name, tasks.tasks, tasks.names, library)


def transfer_config(lib_cfg: config.Config, steps: int, train: str, w_fit: str = config.TRANSFER_W_FIT,
                    w_lr: float | None = None, eval_every: int = 1_000) -> config.Config:
    """The paper's transfer protocol: 1K random steps fill the buffer, then learning. w_fit and
    w_lr (how w' is fitted) apply where w' is all that learns or w' and the new skills; a learner
    from scratch keeps the library's settings."""
    fit = {} if train == "all" else {"w_fit": w_fit, "w_learning_rate": w_lr}
    return dataclasses.replace(lib_cfg, train=train, steps=steps, learning_starts=1_000,
                               eval_every=eval_every, buffer_size=steps, **fit)


@dataclasses.dataclass(frozen=True)
class Spec:
    """One transfer of a program that may hold many: its agents are the program's run ``run``
    (``config.AgentId``), and ``options`` are transfer_groups' keywords (steps, finetune, w_fit,
    w_lr, eval_every, scratch); ``dynamics``: the arm it steps, as data of the library's env of
    another arm of its shape (``Env.dynamics``), or None: that env's own."""
    run: str
    library: Library
    family: tasks_lib.Task
    options: dict
    dynamics: Any = None


def common_families(specs: list[Spec]) -> list[tasks_lib.Task]:
    """Each spec's family with as many goal terms as the program's most (the same rewards): goal
    and speed families then have one shape, so their agents share groups and compiled measures."""
    g = max(spec.family.num_goal_terms for spec in specs)
    return [tasks_lib.with_goal_terms(spec.family, g) for spec in specs]


def program_groups(specs: list[Spec]) -> tuple[list[compiled.Group], list[dict], list[tasks_lib.Task]]:
    """Every spec's groups in one program (transfers that differ by their tasks only share a
    group: their families are brought to one number of goal terms), each spec's transfer configs
    and its family as the program runs it."""
    groups, configs, families = [], [], common_families(specs)
    for spec, family in zip(specs, families):
        mine, cfgs = transfer_groups(spec.library, family, run=spec.run, dynamics=spec.dynamics, **spec.options)
        groups += mine
        configs.append(cfgs)
    return compiled.merge_groups(groups), configs, families


def train_transfers(specs: list[Spec], progress=True, state_dir: pathlib.Path | None = None,
                    desc: str = "transfer", measured: bool = True, any_code: bool = False,
                    curves: LiveCurves | None = None) -> list[Transferred]:
    """Train every spec's transfer in one compiled program, then, unless not ``measured``, measure
    both reward-prediction errors of its GPI and fine-tuned agents and the best single skill's
    return on each task in one more (``sfjax.phases.measure``); one Transferred per spec. Every library
    must hold the same seeds. ``curves`` get every evaluation period's numbers, then the NMSEs."""
    first = specs[0].library
    if any((s.library.seeds, s.library.first_seed) != (first.seeds, first.first_seed) for s in specs):
        raise ValueError("transfers in one program need libraries of the same seeds")
    groups, configs, families = program_groups(specs)
    trained = driver.train_groups(groups, first.seeds, desc=desc, progress=progress, state_dir=state_dir,
                                  first_seed=first.first_seed, any_code=any_code, curves=curves)
    by_agent = trained.metrics
    if measured:
        skills = measure.skill_batches([(spec.run, spec.library, family) for spec, family in zip(specs, families)],
                                       [spec.dynamics for spec in specs])
        found = measure.measure(measure.error_batches(groups, trained.stacked), skills, first.first_seed, first.seeds)
        by_agent = {a: dataclasses.replace(m, measured=found.get(a, m.measured)) for a, m in by_agent.items()}
        if curves is not None:
            curves.write(groups[0].phase.agent.cfg.steps, measured_values(found))
    results = []
    for spec, cfgs in zip(specs, configs):
        mine = trained.of_run(spec.run)
        results.append(Transferred({a: p for a, p in mine.params.items() if a.role != "scratch"}, cfgs,
                                   {a: by_agent[a] for a in mine.metrics}, mine.traces))
    return results


def scratch_config(library: Library) -> config.Config:
    """The learner from scratch: the representation agent at the library's settings (d, widths,
    steps), forced as the library's learnt-feature agents are, or as the paper's method is
    (``Config.forced``) beside a library of reward features alone, whose configs are unforced."""
    learnt = [c for c in library.configs.values() if c.features == "learnt"]
    scratch = config.agent_configs(learnt[0] if learnt else library.configs[library.agents[0]], ["representation"])
    return scratch["representation"] if learnt else dataclasses.replace(scratch["representation"], forced=config.Config.forced)


def transfer_groups(library: Library, family: tasks_lib.Task, steps: int, finetune: bool,
                    w_fit: str = config.TRANSFER_W_FIT,
                    w_lr: float | None = None, eval_every: int = 1_000, scratch: bool = True,
                    overrides: dict | None = None, run: str = "", dynamics: Any = None):
    """The transfer's groups of agents (GPI, the learner from scratch unless not ``scratch``,
    fine-tuned), the program's run ``run``, and the transfer config of each agent. ``overrides``:
    Config fields set on every agent's transfer config (say batch_size), checked by Config;
    ``dynamics``: every agent's arm as data (``Spec``)."""
    overrides = overrides or {}
    ids = lambda role, tree: {AgentId(agent, role, run): value for agent, value in tree.items()}
    n_tasks = tasks_lib.num_tasks(family)
    env = library.env

    phases = lambda lib_tasks, mask: lambda cfg: make_train(cfg, env, lib_tasks, family, mask)
    configs = {a: dataclasses.replace(transfer_config(c, steps, "w", w_fit, w_lr, eval_every), **overrides)
               for a, c in library.configs.items()}
    # the library's params with w' = 0, of the size the group's agent gives w
    with_w = lambda a, phase: {**library.params[a.agent], "w": np.zeros((library.seeds, n_tasks, phase.agent.d), np.float32)}
    arm = None if dynamics is None else lambda agent: dynamics
    groups = compiled.groups_by_config(ids("gpi", configs), phases(library.tasks, "gpi"), with_w, arm)
    transferring = ids("gpi", configs)

    if scratch:
        scratch_cfg = dataclasses.replace(transfer_config(scratch_config(library), steps, "all", eval_every=eval_every),
                                          **overrides)
        groups += compiled.groups_by_config({AgentId("representation", "scratch", run): scratch_cfg},
                                            phases(family, "own"), dynamics=arm)
        transferring[AgentId("representation", "scratch", run)] = scratch_cfg  # for the provenance; it stores nothing

    if finetune:
        ft_configs = {a: dataclasses.replace(c, train="finetune") for a, c in configs.items()}
        new_skills = lambda a, phase: phase.agent.new_skills(with_w(a, phase))  # the library's skill 0, copied per task
        groups += compiled.groups_by_config(ids("finetuned", ft_configs), phases(library.tasks, "gpi"), new_skills, arm)
        transferring.update(ids("finetuned", ft_configs))
    return groups, transferring


def write_transfer(run_dir: pathlib.Path, result: Transferred, library: Library, tasks: tasks_lib.TaskSet,
                   command: list[str] | None = None) -> None:
    """The transfer's run folder: its agents' orbax checkpoint (w' and the fine-tuned skills; the
    skills' own tasks stay in the library), metrics.json, eval.csv, final_returns.csv, the plot."""
    locks.writing(run_dir)
    run = layout.Run(run_dir)
    stored.save(run.params, result.as_stored(library, tasks))
    by_agent = result.metrics
    header = {"provenance": metrics.provenance(command, {a.name: c for a, c in result.configs.items()}),
              "library": str(library.path), "library_digest": library.digest, "tasks": tasks.names,
              "task_vectors": tasks_lib.to_json(tasks.tasks), "arm": library.env.arm,
              "library_arm": library.arm}
    metrics.write_metrics(run.metrics, by_agent, header)
    metrics.write_eval_csv(run.eval_csv, by_agent, tasks.names, library.first_seed)
    metrics.write_final_table(run.final_returns, by_agent, tasks.names)
    plots.plot_curves(by_agent, f"Transfer to the {tasks.name} tasks (library d = {library.d})",
                      run.plot(f"transfer_{tasks.name}"))


def run_transfer(library: Library, tasks: tasks_lib.TaskSet, run_dir: pathlib.Path, options: dict,
                 progress: bool | str = True, command: list[str] | None = None, measured: bool = True,
                 any_code: bool = False, log: str = "tensorboard") -> Transferred:
    """Train (``options``: transfer_groups' keywords), measure unless not ``measured``, write the
    run folder; returns what trained."""
    with LiveCurves(log, {"": run_dir}, library.first_seed) as curves:
        result, = train_transfers([Spec("", library, tasks.tasks, options)], progress, layout.Run(run_dir).state,
                                  desc=f"{tasks.name} transfer", measured=measured, any_code=any_code, curves=curves)
    write_transfer(run_dir, result, library, tasks, command)
    return result


def load_transferred(run_dir: pathlib.Path, env: Env, library_dir: pathlib.Path | None = None) -> stored.TransferAgents:
    """A transfer run folder's stored agents, with the library they transferred from (its run folder
    as the transfer recorded it, unless ``library_dir``), its skills acting in ``env``. Raises
    LibraryError."""
    run_dir = pathlib.Path(run_dir)
    run = layout.Run(run_dir)
    if run.library.is_dir() and not run.params.exists():
        raise stored.LibraryError(f"{run_dir} is a library's run folder, not a transfer's: pass it as --library")
    if not run.params.is_dir() or not run.metrics.is_file():
        raise stored.LibraryError(f"no finished transfer in {run_dir} (no {layout.PARAMS}/ and {layout.METRICS}): pass a "
                                  "transfer's run folder, say runs/transfer-speed-d32")
    meta = files.read_json(run.metrics)
    library = stored.run_library(library_dir or pathlib.Path(meta["library"]).parent, env)
    return stored.load_transfer_agents(run.params, library, meta["tasks"])
