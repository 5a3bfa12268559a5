"""Skill libraries and run states on disk with orbax.

A library folder holds one orbax checkpoint with two items: ``params`` ({agent: params with a
leading seed axis}) and ``meta`` (JSON: each agent's config, the task family, the seeds);
``load_library`` returns it as a typed ``Library``. Format 1 (before per-agent configs) stored
one config for every agent; it loads unchanged, each agent's feature kind taken from its name.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import Config

FORMAT = 2


class LibraryError(ValueError):
    """A library folder that is missing, partial or incompatible."""


class CheckpointError(ValueError):
    """A run checkpoint that is partial, corrupt or written by another config."""


@dataclasses.dataclass(frozen=True)
class Library:
    params: dict  # agent -> params with a leading seed axis
    configs: dict[str, Config]  # agent -> the config it was trained with
    seeds: int
    family: str  # the family's name ("library")
    tasks: tasks_lib.Task  # the skills' tasks
    path: pathlib.Path | None = None
    first_seed: int = 0  # the library's seeds are first_seed, ..., first_seed + seeds - 1

    @property
    def agents(self) -> list[str]:
        return list(self.params)

    @property
    def d(self) -> int:
        return next(iter(self.configs.values())).d


def task_to_json(family: tasks_lib.Task) -> dict:
    return {k: np.asarray(v).tolist() for k, v in dataclasses.asdict(family).items()}


def task_from_json(data: dict) -> tasks_lib.Task:
    fields = {k: np.asarray(v, np.float32) for k, v in data.items()}
    # JSON keeps no shape of an empty list: tasks without goal terms come back as (..., 0)
    fields["goal"] = fields["goal"].reshape(*fields["goal_weight"].shape, 2)
    return tasks_lib.Task(**fields)


def save_library(path: pathlib.Path, library: Library) -> None:
    meta = {
        "format": FORMAT,
        "configs": {agent: dataclasses.asdict(library.configs[agent]) for agent in sorted(library.params)},
        "agents": sorted(library.params),
        "family": library.family,
        "tasks": task_to_json(library.tasks),
        "seeds": library.seeds,
        "first_seed": library.first_seed,
    }
    params = library.params
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        ckpt.save(
            pathlib.Path(path).absolute(), force=True,  # a resumed run writes its library again
            args=ocp.args.Composite(params=ocp.args.StandardSave(jax.device_get(params)),
                                    meta=ocp.args.JsonSave(meta)),
        )


def load_library(path: pathlib.Path) -> Library:
    """Raises LibraryError naming what is wrong."""
    path = pathlib.Path(path).absolute()
    if not path.is_dir():
        raise LibraryError(f"no skill library at {path}; run `python -m sfjax.run library` first")
    try:
        with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
            meta = ckpt.restore(path, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
            params = ckpt.restore(path, args=ocp.args.Composite(params=ocp.args.StandardRestore())).params
    except Exception as err:  # orbax raises many types for a partial or corrupt folder
        raise LibraryError(f"the skill library at {path} is partial or corrupt ({type(err).__name__}: {err})") from err
    if meta.get("format") not in (1, FORMAT):
        raise LibraryError(f"the skill library at {path} has format {meta.get('format')}, expected {FORMAT}")
    if sorted(params) != meta["agents"]:
        raise LibraryError(f"the skill library at {path} lists agents {meta['agents']} but holds {sorted(params)}")
    if meta["format"] == 1:
        configs = config.agent_configs(Config(**meta["config"]), meta["agents"])
    else:
        configs = {agent: Config(**c) for agent, c in meta["configs"].items()}
    return Library(params={a: params[a] for a in meta["agents"]}, configs=configs, seeds=meta["seeds"],
                   family=meta["family"], tasks=task_from_json(meta["tasks"]), path=path,
                   first_seed=meta.get("first_seed", 0))


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


class RunCheckpoints:
    """The whole training state of a phase (parameters, optimiser, target network, buffer, env
    states, keys, step) and its metrics so far, saved atomically by orbax after each chunk.

    ``meta`` (the config and what else must match) is stored beside; restoring under another
    meta raises a CheckpointError that names the differing fields.
    """

    def __init__(self, path: pathlib.Path, meta: dict):
        self.path = pathlib.Path(path).absolute()
        self.meta = json.loads(json.dumps(meta))  # as JSON will give it back
        self.manager = ocp.CheckpointManager(
            self.path, options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True),
            item_names=("state", "history", "meta"),  # "metrics" is reserved by orbax
        )

    def latest_chunk(self) -> int | None:
        return self.manager.latest_step()

    @staticmethod
    def _flat(tree) -> dict:
        """Leaves by path, typed PRNG keys as their raw data, without the empty arrays orbax
        refuses (MJX data has some)."""
        leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
        raw = lambda x: jax.random.key_data(x) if _is_key(x) else x
        return {jax.tree_util.keystr(p): raw(x) for p, x in leaves if np.size(x) > 0}

    @staticmethod
    def _unflat(flat: dict, like):
        paths, treedef = jax.tree_util.tree_flatten_with_path(like)

        def leaf(path, x):
            saved = flat.get(jax.tree_util.keystr(path))
            if saved is None:
                return x
            # placed as the fresh state is (orbax commits what it restores, and a committed
            # input is another program to jit: a resumed run would compile its phase again)
            if not isinstance(x, jax.Array):  # host arrays (metrics so far), written into later
                return np.array(saved)
            saved = np.asarray(saved)
            saved = jax.device_put(saved, x.sharding) if x.committed else jnp.asarray(saved)
            return jax.random.wrap_key_data(saved, impl=jax.random.key_impl(x)) if _is_key(x) else saved

        return jax.tree_util.tree_unflatten(treedef, [leaf(p, x) for p, x in paths])

    def save(self, chunk: int, state, metrics) -> None:
        """Start writing the chunk's checkpoint; orbax writes it in a thread while the next chunk
        trains (the next save, or close, waits for it). It writes host copies, so that the next
        chunk may donate the state's buffers and the runner fill in the metrics array."""
        host = lambda tree: jax.tree.map(np.array, jax.device_get(self._flat(tree)))
        self.manager.save(chunk, args=ocp.args.Composite(
            state=ocp.args.StandardSave(host(state)), history=ocp.args.StandardSave(host(metrics)),
            meta=ocp.args.JsonSave(self.meta)))

    def restore(self, chunk: int, like_state, like_metrics):
        try:
            meta = self.manager.restore(chunk, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
        except Exception as err:
            raise CheckpointError(f"checkpoint {self.path}/{chunk} is partial or corrupt ({type(err).__name__}: {err})") from err
        diff = sorted(k for k in set(meta) | set(self.meta) if meta.get(k) != self.meta.get(k))
        if diff:
            detail = "; ".join(f"{k}: saved {meta.get(k)!r}, now {self.meta.get(k)!r}" for k in diff)
            raise CheckpointError(f"checkpoint {self.path} was written by an incompatible run ({detail})")
        abstract = lambda tree: jax.tree.map(ocp.utils.to_shape_dtype_struct, tree)
        try:
            out = self.manager.restore(chunk, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract(self._flat(like_state))),
                history=ocp.args.StandardRestore(abstract(self._flat(like_metrics)))))
        except Exception as err:
            raise CheckpointError(f"checkpoint {self.path}/{chunk} is partial or corrupt ({type(err).__name__}: {err})") from err
        return self._unflat(out.state, like_state), self._unflat(out.history, like_metrics)

    def close(self) -> None:
        self.manager.close()
