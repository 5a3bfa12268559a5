"""The library phase from Python and the command line alike: ``train_library`` and ``load_library``."""

from __future__ import annotations

import dataclasses
import pathlib

import sfjax.api.inputs as inputs
from sfjax.api._folders import DEFAULT_OUT, claimed
from sfjax.api._views import final_video
from sfjax.envs import reacher
from sfjax.envs.base import Env
from sfjax.phases.library import library_settings, library_tasks, run_library
from sfjax.storage import layout, metrics, stored
from sfjax.storage.stored import Library, LibraryError


def _env_of(arm: dict | None, found: pathlib.Path) -> Env:
    """The env of an arm ``found`` (a metrics.json) records; the bundled Reacher where there is no
    such file (an unfinished run, or no run, which loading it then names)."""
    if not found.is_file():
        return reacher.ENV
    if arm is None:
        raise LibraryError(f"{found.parent} ran in an env that is not an arm sfjax builds: pass the env it ran in (env=)")
    try:
        return reacher.env_of(arm)
    except ValueError as err:
        raise LibraryError(f"the arm {found} records: {err}") from None


def recorded_env(run_dir: str | pathlib.Path) -> Env:
    """The env of the arm a run folder's metrics.json records (the bundled Reacher where it has none)."""
    found = layout.Run(pathlib.Path(run_dir)).metrics
    return _env_of(metrics.recorded_arm(found) if found.is_file() else None, found)


def load_library(path: str | pathlib.Path, env: Env | None = None) -> Library:
    """A stored library from its run folder (``runs/library-d32``) or its ``library/`` folder, its
    skills acting in ``env`` (unless given, the arm its run was trained on), with the metrics its
    run recorded."""
    path = pathlib.Path(path)
    if (path / "meta").is_dir():  # the library/ folder itself
        library, run_dir = stored.load_library(path, env or reacher.ENV), path.parent
    else:
        library, run_dir = stored.run_library(path, env or reacher.ENV), path
    if env is not None:
        return library
    return dataclasses.replace(library, env=_env_of(library.arm, layout.Run(run_dir).metrics))


def train_library(agents: str | list[str] = "all", *, d: int = 32, seeds: int | None = None, steps: int | None = None,
                  first_seed: int = 0, preset: str = "quick", out: str | pathlib.Path = DEFAULT_OUT, force: bool = False,
                  resume: bool = False, resume_any_code: bool = False, video: bool = True, drop_state: bool = False,
                  progress: bool | str = True, log: str = "tensorboard", env: Env = reacher.ENV,
                  command: list[str] | None = None, **fields) -> Library:
    """Train the library of ``agents`` (names of sfjax.config.AGENTS, or "all") into
    ``out/library-d<d>`` and return it loaded. ``seeds`` and ``steps`` default to the ``preset``'s
    (``sfjax.config.PRESETS``); the seeds are first_seed, first_seed + 1, ... (those a larger run
    from 0 gives them); ``fields``: any other Config field, say hidden=128. An existing run folder
    needs ``resume`` (continue a killed run with the same arguments; checkpoints written by other
    code only with ``resume_any_code``) or ``force`` (start again). ``video``: show.gif of the
    final greedy policy in the run folder; ``drop_state``: the training state (state/, which
    --resume needs) removed once the run succeeded; ``log``: the live curves, "tensorboard" (event files in
    the run folder), "wandb" or "none". ``command``: the command line recorded in metrics.json."""
    names = inputs.agent_names(agents)
    inputs.check_fields("train_library", fields)
    inputs.log_kind(log)
    cfg = inputs.library_config(preset, d, steps, fields, env.episode_length)
    seeds = inputs.count("seeds", inputs.preset(preset).seeds if seeds is None else seeds)
    first_seed = inputs.count("first-seed", first_seed)
    inputs.warn_if_nothing_learns([cfg])
    run_dir = pathlib.Path(out) / layout.library_name(d, env.name)
    with claimed(run_dir, "library", library_settings(cfg, names, seeds, first_seed, env), force, resume, resume_any_code,
                 command, finished=layout.LIBRARY, drop_state=drop_state):
        trained = run_library(cfg, names, seeds, run_dir, env, progress=progress, command=command, first_seed=first_seed,
                              any_code=resume_any_code, log=log)
        if video:
            skills = library_tasks(env)
            final_video(trained.traces, run_dir, skills, len(skills.names), env, lambda: load_library(run_dir, env))
    return load_library(run_dir, env)
