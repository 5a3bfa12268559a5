"""Skill libraries on disk with orbax: parameters of every agent and seed, with their metadata.

A library folder holds one orbax checkpoint with two items: ``params`` ({agent: params with a
leading seed axis}) and ``meta`` (JSON: the config, the agents, the task family, the seeds).
"""

from __future__ import annotations

import dataclasses
import pathlib

import jax
import numpy as np
import orbax.checkpoint as ocp

from sfjax import tasks as tasks_lib
from sfjax.config import Config

FORMAT = 1


class LibraryError(ValueError):
    """A library folder that is missing, partial or incompatible."""


def task_to_json(family: tasks_lib.Task) -> dict:
    return {k: np.asarray(v).tolist() for k, v in dataclasses.asdict(family).items()}


def task_from_json(data: dict) -> tasks_lib.Task:
    return tasks_lib.Task(**{k: np.asarray(v, np.float32) for k, v in data.items()})


def save_library(path: pathlib.Path, params: dict, cfg: Config, family_name: str,
                 family: tasks_lib.Task, seeds: int) -> None:
    meta = {
        "format": FORMAT,
        "config": dataclasses.asdict(cfg),
        "agents": sorted(params),
        "family": family_name,
        "tasks": task_to_json(family),
        "seeds": seeds,
    }
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        ckpt.save(
            pathlib.Path(path).absolute(),
            args=ocp.args.Composite(params=ocp.args.StandardSave(jax.device_get(params)),
                                    meta=ocp.args.JsonSave(meta)),
        )


def load_library(path: pathlib.Path) -> tuple[dict, dict]:
    """Returns (params, meta); raises LibraryError naming what is wrong."""
    path = pathlib.Path(path).absolute()
    if not path.is_dir():
        raise LibraryError(f"no skill library at {path}; run `python -m sfjax.run library` first")
    try:
        with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
            meta = ckpt.restore(path, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
            params = ckpt.restore(path, args=ocp.args.Composite(params=ocp.args.StandardRestore())).params
    except Exception as err:  # orbax raises many types for a partial or corrupt folder
        raise LibraryError(f"the skill library at {path} is partial or corrupt ({type(err).__name__}: {err})") from err
    if meta.get("format") != FORMAT:
        raise LibraryError(f"the skill library at {path} has format {meta.get('format')}, expected {FORMAT}")
    if sorted(params) != meta["agents"]:
        raise LibraryError(f"the skill library at {path} lists agents {meta['agents']} but holds {sorted(params)}")
    return params, meta


def config_from_meta(meta: dict) -> Config:
    return Config(**meta["config"])
