"""What a run stores, typed: a skill ``Library`` and a transfer's ``TransferAgents`` (the w' and new
skills it learnt on a library's skills), each as one orbax checkpoint (``save``, ``load_library``,
``run_library``, ``load_transfer_agents``).

A checkpoint folder holds one orbax checkpoint with two items: ``params`` ({agent: params with a
leading seed axis}) and ``meta`` (JSON: each agent's config, the task family, the seeds, a CRC-32
of every array and one of the meta itself, checked on load: a flipped bit is refused, never
loaded as data). A checkpoint of an older format is refused with one line naming the script that
migrates it (``files.MIGRATE``). The env a library's skills act in is not stored: its loader
names it.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import zlib

import jax
import numpy as np
import orbax.checkpoint as ocp

from sfjax import tasks as tasks_lib
from sfjax.config import Config
from sfjax.envs.base import Env
from sfjax.storage import files, layout, locks, metrics
from sfjax.storage.checkpoints import brief
from sfjax.storage.files import digests, mismatch

FORMAT = 4  # older ones: 3, before Config.forced; 2, configs without loss weights; 1, one config


class LibraryError(ValueError):
    """A library folder that is missing, partial or incompatible."""


def _flat_params(params) -> dict:
    return {jax.tree_util.keystr(p): np.asarray(x) for p, x in jax.tree_util.tree_flatten_with_path(params)[0]}


def _meta_digest(meta: dict) -> str:
    body = {k: v for k, v in meta.items() if k != "digest"}
    return f"{zlib.crc32(json.dumps(body, sort_keys=True).encode()):08x}"


@dataclasses.dataclass(frozen=True)
class Library:
    params: dict  # agent -> params with a leading seed axis
    configs: dict[str, Config]  # agent -> the config it was trained with
    seeds: int
    family: str  # the family's name ("library")
    tasks: tasks_lib.Task  # the skills' tasks
    path: pathlib.Path | None = None
    first_seed: int = 0  # the library's seeds are first_seed, ..., first_seed + seeds - 1
    env: Env | None = None  # the env the skills act in: the loader's (not stored); None only to save
    digest: str | None = None  # its meta's digest, which covers every array's: what a transfer is bound to
    metrics: dict | None = None  # {AgentId: AgentMetrics} its run recorded (metrics.json), where loaded from its run folder
    arm: dict | None = None  # the arm it was trained on (``Env.arm``), as its run folder's metrics.json records it

    @property
    def agents(self) -> list[str]:
        return list(self.params)

    @property
    def d(self) -> int:
        return next(iter(self.configs.values())).d


@dataclasses.dataclass(frozen=True)
class TransferAgents:
    """A transfer's stored agents: each GPI agent's w' (its "w") and each fine-tuned agent's new
    skills, on the transfer's tasks; every agent acts by the skills of ``library``."""

    params: dict  # agent (display name) -> params with a leading seed axis
    configs: dict[str, Config]  # agent -> its transfer config
    family: str  # the transfer's task set's name ("speed", "custom-...")
    tasks: tasks_lib.Task  # the transfer's tasks
    task_names: list[str]
    library: Library  # the skills' library
    path: pathlib.Path | None = None

    agents, d = Library.agents, Library.d

    @property
    def seeds(self) -> int:
        return self.library.seeds

    @property
    def first_seed(self) -> int:
        return self.library.first_seed

    @property
    def env(self) -> Env:
        return self.library.env


def save(path: pathlib.Path, stored: Library | TransferAgents) -> None:
    """Write a library or a transfer's agents (their library is stored on its own) to ``path``."""
    meta = {
        "format": FORMAT,
        "configs": {agent: dataclasses.asdict(stored.configs[agent]) for agent in sorted(stored.params)},
        "agents": sorted(stored.params),
        "family": stored.family,
        "tasks": tasks_lib.to_json(stored.tasks),
        "seeds": stored.seeds,
        "first_seed": stored.first_seed,
    }
    params = jax.device_get(stored.params)
    meta["arrays"] = digests(_flat_params(params))
    meta["digest"] = _meta_digest(meta)
    # into a new folder renamed over the old: a failed write leaves the previous library whole
    with files.replaced(pathlib.Path(path).absolute()) as tmp, ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        ckpt.save(tmp, args=ocp.args.Composite(params=ocp.args.StandardSave(params), meta=ocp.args.JsonSave(meta)))


def run_library(run_dir: pathlib.Path, env: Env) -> Library:
    """The library of a library run folder (``runs/library-d32``); a LibraryError that says what
    the folder is instead (a file, a transfer, an unfinished library) and what to pass."""
    run_dir = pathlib.Path(run_dir)
    run = layout.Run(run_dir)
    if run_dir.is_file():
        raise LibraryError(f"{run_dir} is a file; pass a library's run folder, say runs/library-d32")
    if (run_dir / "_CHECKPOINT_METADATA").exists():
        raise LibraryError(f"{run_dir} is a stored checkpoint itself; pass the run folder that holds it, {run_dir.parent}")
    for log, what in ((run.protocol_log, "a protocol's"), (run.sweep_log, "a sweep's")):
        if log.exists():
            inner = sorted(p.name for p in run_dir.iterdir() if (run / p.name).library.is_dir())
            raise LibraryError(f"{run_dir} is {what} folder; pass one of its libraries"
                               + (f", say {run_dir / inner[0]}" if inner else " (none is finished yet)"))
    if run.params.is_dir() and not run.library.exists():
        raise LibraryError(f"{run_dir} is a transfer's run folder, not a library's: pass it as --transfer "
                           "(show), or pass the library it transferred from")
    writer = locks.writer(run_dir)
    if not run.library.exists() and writer:
        raise LibraryError(f"the library in {run_dir} is being trained now, by process {writer}; wait for it to end")
    if not run.library.exists() and run.state.is_dir():
        raise LibraryError(f"the library in {run_dir} is unfinished (its training stopped before the end): "
                           f"continue it with `python -m sfjax.run library --resume --out {run_dir.parent}` "
                           "and the flags it was started with")
    if not run_dir.is_dir():
        raise LibraryError(f"no run folder at {run_dir}; run `python -m sfjax.run library` first, or pass the "
                           "run folder it wrote (say runs/library-d32)")
    if not run.metrics.is_file():
        return _library(run.library, env, None)
    by_agent, arm = metrics.read_run(run.metrics)
    return dataclasses.replace(_library(run.library, env, arm), metrics=by_agent)


def load_library(path: pathlib.Path, env: Env) -> Library:
    """The library at ``path``, its skills acting in ``env``, with the arm its run folder's
    metrics.json records; raises LibraryError naming what is wrong."""
    recorded = layout.Run(pathlib.Path(path).absolute().parent).metrics  # beside a library in its run folder
    return _library(path, env, metrics.recorded_arm(recorded) if recorded.is_file() else None)


def _library(path: pathlib.Path, env: Env, arm: dict | None) -> Library:
    path = pathlib.Path(path).absolute()
    if not path.is_dir():
        raise LibraryError(f"no skill library in {path.parent} (it has no library/ folder); pass a library's "
                           "run folder, say runs/library-d32, or run `python -m sfjax.run library` first")
    params, configs, meta = _load(path)
    return Library(params=params, configs=configs, seeds=meta["seeds"], family=meta["family"],
                   tasks=tasks_lib.from_json(meta["tasks"]), path=path, first_seed=meta["first_seed"], env=env,
                   digest=meta["digest"], arm=arm)


def load_transfer_agents(path: pathlib.Path, library: Library, task_names: list[str]) -> TransferAgents:
    """A transfer's agents at ``path``, acting by ``library``'s skills; raises LibraryError."""
    path = pathlib.Path(path).absolute()
    params, configs, meta = _load(path)
    if (meta["seeds"], meta["first_seed"]) != (library.seeds, library.first_seed):
        raise LibraryError(f"the transfer at {path} holds seeds {meta['first_seed']} to "
                           f"{meta['first_seed'] + meta['seeds'] - 1}, its library at {library.path} others")
    return TransferAgents(params, configs, meta["family"], tasks_lib.from_json(meta["tasks"]), task_names, library, path)


def written_at(path: pathlib.Path) -> int | None:
    """When the checkpoint at ``path`` was committed, as orbax records it (ns since the epoch), or
    None where it records none (a checkpoint unfinished, or not one)."""
    try:
        return int(json.loads((pathlib.Path(path) / "_CHECKPOINT_METADATA").read_text())["commit_timestamp_nsecs"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def current(meta: dict) -> bool:
    """Whether a checkpoint's meta is of today's format, with its digests and first seed."""
    return meta.get("format") == FORMAT and all(key in meta for key in ("digest", "arrays", "first_seed"))


def _load(path: pathlib.Path) -> tuple[dict, dict[str, Config], dict]:
    """A checkpoint's params and configs by agent, and its meta, each array checked against its digest."""
    try:
        with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
            meta = ckpt.restore(path, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
            params = ckpt.restore(path, args=ocp.args.Composite(params=ocp.args.StandardRestore())).params
    except Exception as err:  # orbax raises many types for a partial or corrupt folder
        raise LibraryError(f"the skill library at {path} is partial or corrupt ({brief(err)}); train it again "
                           "(--force) or restore a copy") from None
    if not current(meta):
        raise LibraryError(f"the skill library at {path} has format {meta.get('format')}, written by older sfjax: "
                           f"`python {files.MIGRATE} FOLDER` rewrites it in today's format {FORMAT}")
    damaged = None
    if meta["digest"] != _meta_digest(meta):
        damaged = "its meta (configs, tasks, seeds)"
    elif mismatch(_flat_params(params), meta["arrays"]):
        damaged = f"its array params{mismatch(_flat_params(params), meta['arrays'])}"
    if damaged:
        raise LibraryError(f"the skill library at {path} is damaged: {damaged} does not match the digest saved "
                           "with it; train it again (--force) or restore a copy")
    if sorted(params) != meta["agents"]:
        raise LibraryError(f"the skill library at {path} lists agents {meta['agents']} but holds {sorted(params)}")
    return {a: params[a] for a in meta["agents"]}, {a: Config(**c) for a, c in meta["configs"].items()}, meta
