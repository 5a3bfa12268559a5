"""The library phase: train the skill library of every agent and seed, store it, plot it."""

from __future__ import annotations

import dataclasses
import functools
import pathlib

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.envs import arm_models
from sfjax.envs.base import Env
from sfjax.loop import driver
from sfjax.loop import compiled
from sfjax.loop.phase import make_train
from sfjax.storage import layout, locks, metrics, stored
from sfjax.storage.live_curves import LiveCurves
from sfjax.views import plots

LIBRARY = "library"  # the family of the skills: the env's (``Env.goal_rings``)


def library_tasks(env: Env) -> tasks_lib.TaskSet:
    """The skill library's tasks in ``env``."""
    return tasks_lib.named_family(LIBRARY, env)


def library_phase(env: Env):
    """config -> the library phase of that config in ``env`` (``sfjax.loop.phase.make_train``): each library
    task by its own skill."""
    family = library_tasks(env).tasks
    return functools.partial(make_train, env=env, library=family, family=family, mask="own")


def library_groups(cfg: config.Config, agents: list[str], env: Env, run: str = "") -> tuple[dict, list[compiled.Group]]:
    """({agent: config}, the groups that train them in ``env``, as the program's run ``run``)."""
    configs = config.agent_configs(cfg, agents)
    ids = {config.AgentId(agent, "library", run): c for agent, c in configs.items()}
    return configs, compiled.groups_by_config(ids, library_phase(env))


def library_settings(cfg: config.Config, agents: list[str], seeds: int, first_seed: int, env: Env) -> dict:
    """What a library run folder's run.json records (sfjax.storage.rundir): a resume must repeat it."""
    return {"config": dataclasses.asdict(cfg), "agents": agents, "seeds": seeds, "first_seed": first_seed,
            "arm": arm_models.settings(env.arm)}


def write_library(run_dir: pathlib.Path, env: Env, configs: dict, seeds: int, params: dict, by_agent: dict,
                  command: list[str] | None = None, first_seed: int = 0) -> None:
    """The library folder: orbax checkpoint, metrics.json, eval.csv, final_returns.csv (the NMSE
    columns nan: a library measures none) and library.png; params and by_agent by
    ``config.AgentId``, configs by agent name."""
    locks.writing(run_dir)
    run, skills = layout.Run(run_dir), library_tasks(env)
    stored.save(run.library, stored.Library({a.name: p for a, p in params.items()}, configs, seeds, skills.name,
                                            skills.tasks, first_seed=first_seed))
    metrics.write_metrics(run.metrics, by_agent, {"provenance": metrics.provenance(command, configs), "arm": env.arm})
    metrics.write_eval_csv(run.eval_csv, by_agent, skills.names, first_seed)
    metrics.write_final_table(run.final_returns, by_agent, skills.names)
    d = next(iter(configs.values())).d
    plots.plot_curves(by_agent, f"Skill library (d = {d})", run.plot("library"))


def run_library(cfg: config.Config, agents: list[str], seeds: int, run_dir: pathlib.Path, env: Env,
                progress: bool | str = True, command: list[str] | None = None, first_seed: int = 0,
                any_code: bool = False, log: str = "tensorboard") -> driver.Trained:
    """Seeds first_seed, ..., first_seed + seeds - 1 (the seeds a larger run gives them). Resumes
    from run_dir/state when a killed run left checkpoints there. ``command``: the command-line
    arguments, recorded in metrics.json; ``any_code``: resume checkpoints written by other code;
    ``log``: where the live curves go (``storage.live_curves``).
    Returns what the program trained (params, metrics and traces by agent)."""
    configs, groups = library_groups(cfg, agents, env)
    with LiveCurves(log, {"": run_dir}, first_seed) as curves:
        trained = driver.train_groups(groups, seeds, desc="library", progress=progress, state_dir=layout.Run(run_dir).state,
                                      first_seed=first_seed, any_code=any_code, curves=curves).of_run()
    write_library(run_dir, env, configs, seeds, trained.params, trained.metrics, command, first_seed)
    return trained
