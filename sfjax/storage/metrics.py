"""What a run measured of each agent, typed (``AgentMetrics``), and its files: metrics.json (what a
reader reads: provenance, configs, final returns, timings, measurements) and curves.npz beside it
(the training episodes and evaluation curves; one writer, ``write_metrics``; one reader,
``read_metrics``), eval.csv and final_returns.csv, with means and 95% confidence intervals over seeds."""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import importlib.metadata
import os
import pathlib
import platform
import shlex
import subprocess
import zipfile

import numpy as np
from scipy import stats

from sfjax.config import AgentId
from sfjax.storage import files, layout


PACKAGES = ("jax", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint")
LOSSES = ("L_r", "L_aux", "L_SF")  # the columns of every losses array, as metrics.json names them


@dataclasses.dataclass(frozen=True)
class Timing:
    """A program's wall time, its first chunk's (the compile or its cache load, and one chunk), its
    rate, where it resumed from (None: it started fresh), and this process's time compiling its
    programs ({program: XLA's seconds} beside the total). Every agent of a program shares it."""

    wall_s: float
    first_chunk_s: float
    agent_steps_per_s: float
    resumed: dict | None = None
    compile_s: float | None = None
    compiles: dict | None = None


@dataclasses.dataclass(frozen=True)
class Measured:
    """What a transfer measures once trained (``sfjax.phases.measure``), over seeds; None: not measured."""

    reward_prediction_nmse: np.ndarray | None = None  # (seeds, tasks): on held-out random-policy transitions
    reward_prediction_nmse_on_policy: np.ndarray | None = None  # (seeds, tasks): on the agent's own episodes
    skill_returns: np.ndarray | None = None  # (seeds, skills, tasks): each library skill's greedy return
    best_skill_return: np.ndarray | None = None  # (seeds, tasks): the best skill's


@dataclasses.dataclass(frozen=True)
class AgentMetrics:
    """One agent's run over its seeds: what training recorded, its program's timing, and what the
    transfer measured after (``Measured``)."""

    episode_return: np.ndarray  # (seeds, episodes): training episodes, epsilon-greedy
    episode_task: np.ndarray  # (seeds, episodes)
    losses: np.ndarray  # (seeds, episodes, 3): mean L_r, L_aux, L_SF over each episode
    eval_return: np.ndarray  # (seeds, evaluations, tasks): greedy
    random_return: np.ndarray  # (seeds, evaluations, tasks): the uniformly random policy
    eval_steps: np.ndarray  # (evaluations,)
    timing: Timing
    measured: Measured = Measured()

    @property
    def final_return(self) -> np.ndarray:
        """The last greedy evaluation: (seeds, tasks)."""
        return np.asarray(self.eval_return)[:, -1]


# the per-episode and per-evaluation arrays, stored in curves.npz beside metrics.json, as these types
CURVES = {"episode_return": np.float32, "episode_task": np.int32, "losses": np.float32, "eval_return": np.float32,
          "random_return": np.float32}


def _fields(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def float32_list(x) -> list | float:
    """A float32 array as nested lists of the shortest decimals that read back as the same float32."""
    x = np.asarray(x)
    return np.array([float(str(v)) for v in x.ravel()], np.float64).reshape(x.shape).tolist()


def as_json(agent: AgentId, m: AgentMetrics) -> dict:
    """metrics.json's entry of one agent: its final returns (seeds, tasks), evaluation steps, timing
    and measurements flat (unmeasured ones left out), which agent and role it is, and which of its
    arrays are float32 (written as the shortest decimals that read back as the same float32)."""
    data = {"final_return": np.asarray(m.final_return, np.float32), "eval_steps": m.eval_steps,
            **dataclasses.asdict(m.timing), **{k: v for k, v in dataclasses.asdict(m.measured).items() if v is not None}}
    float32 = sorted(k for k, v in data.items() if getattr(v, "dtype", None) == np.float32)
    data.update({k: float32_list(data[k]) for k in float32})
    return {**data, "float32": float32, "agent": agent.agent, "role": agent.role}


def from_json(data: dict, curves: dict) -> tuple[AgentId, AgentMetrics]:
    """An entry of metrics.json and its agent's arrays of curves.npz ({field: array}) back as
    (AgentId, AgentMetrics), in float64 and int64 as JSON reads numbers."""
    agent = AgentId(data["agent"], data["role"])
    arrays = {k: np.asarray(v) if isinstance(v, list) else v for k, v in data.items()}
    arrays.update({k: np.asarray(data[k], np.float32).astype(np.float64) for k in data.get("float32", [])})
    arrays.update({k: v.astype(np.float64 if v.dtype.kind == "f" else np.int64) for k, v in curves.items()})
    pick = lambda cls: {k: arrays.get(k) for k in _fields(cls)}
    return agent, AgentMetrics(**{k: arrays[k] for k in [*CURVES, "eval_steps"]}, timing=Timing(**pick(Timing)),
                               measured=Measured(**pick(Measured)))


def write_metrics(path: pathlib.Path, by_agent: dict[AgentId, AgentMetrics], header: dict) -> None:
    """curves.npz (every agent's training episodes and evaluation curves, as "AGENT/FIELD") and
    then metrics.json: ``header`` (provenance and what the run was) with the losses' column names
    and the digests of curves.npz's arrays, then one entry per agent by its display name."""
    curves = {f"{a.name}/{k}": np.asarray(getattr(m, k), dtype) for a, m in by_agent.items() for k, dtype in CURVES.items()}
    with files.replaced(pathlib.Path(path).with_name(layout.CURVES)) as tmp, tmp.open("wb") as f:
        np.savez_compressed(f, **curves)
    write_json(path, {**header, "loss_columns": list(LOSSES), "curves": {"file": layout.CURVES, "arrays": files.digests(curves)},
                      **{a.name: as_json(a, m) for a, m in by_agent.items()}})


def _older(path: pathlib.Path, what: str) -> files.DamagedFile:
    return files.DamagedFile(f"{path} was written by older sfjax ({what}): `python {files.MIGRATE} FOLDER` rewrites "
                             "it in today's format")


def _entries(data: dict, path: pathlib.Path) -> dict[AgentId, AgentMetrics]:
    entries = {name: m for name, m in data.items() if isinstance(m, dict) and "eval_steps" in m}
    if any("role" not in m for m in entries.values()):
        raise _older(path, "its entries name no agent and role")
    if "curves" not in data:
        raise _older(path, f"it holds its curves itself, not in {layout.CURVES} beside it")
    curves = _read_curves(path, data["curves"])
    return dict(from_json(m, {k: curves[f"{name}/{k}"] for k in CURVES}) for name, m in entries.items())


def _read_curves(path: pathlib.Path, record: dict) -> dict[str, np.ndarray]:
    """The arrays of the curves.npz a metrics.json records, checked against its digests."""
    found = pathlib.Path(path).with_name(record["file"])
    try:
        with np.load(found) as stored:
            arrays = {k: stored[k] for k in stored.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise files.DamagedFile(f"cannot read {found} ({type(err).__name__}: {str(err)[:100]}); restore a copy, "
                                "or run again with --force") from None
    bad = files.mismatch(arrays, record["arrays"])
    if bad:
        raise files.DamagedFile(f"{found} is damaged: its array {bad} does not match the digest in {path}; restore a "
                                "copy, or run again with --force")
    return arrays


def _arm(data: dict, path: pathlib.Path) -> dict | None:
    if "arm" not in data:
        raise _older(path, "it records no arm")
    return data["arm"]


def read_metrics(path: pathlib.Path) -> dict[AgentId, AgentMetrics]:
    """Every agent's entry of a metrics.json with its curves from curves.npz beside it, by AgentId
    (the header left out); DamagedFile naming the migration script for files of older sfjax."""
    return _entries(files.read_json(path), path)


def recorded_arm(path: pathlib.Path) -> dict | None:
    """The arm (``Env.arm``) a metrics.json records in its header; DamagedFile naming the migration
    script for one written before runs recorded their arm."""
    return _arm(files.read_json(path), path)


def read_run(path: pathlib.Path) -> tuple[dict[AgentId, AgentMetrics], dict | None]:
    """``read_metrics`` and ``recorded_arm`` of one metrics.json, read once."""
    data = files.read_json(path)
    return _entries(data, path), _arm(data, path)


def commit() -> str:
    """The git commit of this source tree: $SFJAX_COMMIT where set (a copied tree may have no git
    metadata, or stale metadata), else git's answer, else "unknown"."""
    if os.environ.get("SFJAX_COMMIT"):
        return os.environ["SFJAX_COMMIT"]
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=pathlib.Path(__file__).parent,
                             capture_output=True, text=True)
    except OSError:  # no git on this machine
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def source_digest(package: pathlib.Path = pathlib.Path(__file__).parents[1]) -> str:
    """A digest of the package's Python sources (paths and contents): names the code that ran
    where the commit cannot, as on a copied tree whose git metadata lags."""
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]


@functools.cache  # read once a process (sfjax.run reads it first): the code it imported, whatever is edited while it runs
def running_code() -> dict:
    """The commit and sources' digest of the code this process runs, for provenance and checkpoints."""
    return {"commit": commit(), "source": source_digest()}


@functools.cache  # read once a process: every checkpoint records it
def host() -> dict:
    """The CPUs a run's numbers depend on: XLA's CPU programs split work by the core count, so bit
    for bit equality holds on one machine kind and core count."""
    try:
        lines = pathlib.Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    model = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")),
                 platform.processor() or "unknown")
    return {"cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "cpu_model": model}


def command_line(args: list[str]) -> str:
    """``python -m sfjax.run ARGS``, or ``python SCRIPT ARGS`` where args[0] is a script (an
    experiment's sys.argv), as a shell would take it."""
    program = ["python"] if args and args[0].endswith(".py") else ["python", "-m", "sfjax.run"]
    return shlex.join([*program, *args])


def provenance(command: list[str] | None, configs: dict) -> dict:
    """What produced a run: the command line, the commit and the sources' digest, package versions,
    the device, the configs."""
    import jax

    def version(package):
        try:
            return importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            return "unknown"

    return {"command": command_line(command) if command is not None else "python API",
            **running_code(), "versions": {p: version(p) for p in PACKAGES},
            "device": jax.devices()[0].device_kind, **host(),
            "matmul_precision": jax.config.jax_default_matmul_precision or "default",
            "configs": {a: dataclasses.asdict(c) for a, c in configs.items()}}


def mean_ci(x: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of the 95% Student-t confidence interval along ``axis``."""
    x = np.asarray(x, np.float64)
    n = x.shape[axis]
    mean = x.mean(axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    half = stats.t.ppf(0.975, n - 1) * x.std(axis, ddof=1) / np.sqrt(n)
    return mean, half


def smooth_episodes(returns: np.ndarray, window: int) -> np.ndarray:
    """Average consecutive episodes in windows of ``window`` along the last axis."""
    n = returns.shape[-1] // window * window
    return returns[..., :n].reshape(*returns.shape[:-1], -1, window).mean(-1)


def to_jsonable(obj):
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "__array__"):  # numpy and jax arrays, numpy scalars
        return np.asarray(obj).tolist()
    return obj


def write_json(path: pathlib.Path, data: dict) -> None:
    files.write_json(path, to_jsonable(data))


def write_eval_csv(path: pathlib.Path, by_agent: dict[AgentId, AgentMetrics], task_names: list[str],
                   first_seed: int = 0) -> None:
    """One row per agent, seed (its number: first_seed, first_seed + 1, ...), evaluation step and task:
    greedy and random-agent returns."""
    with files.replaced(path) as tmp, tmp.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["agent", "seed", "step", "task", "greedy_return", "random_return"])
        for agent, m in by_agent.items():
            greedy, rand = np.asarray(m.eval_return), np.asarray(m.random_return)
            for seed in range(greedy.shape[0]):
                for e, step in enumerate(m.eval_steps):
                    for t, name in enumerate(task_names):
                        out.writerow([agent.name, first_seed + seed, int(step), name, f"{greedy[seed, e, t]:.4f}",
                                      f"{rand[seed, e, t]:.4f}"])


def write_final_table(path: pathlib.Path, by_agent: dict[AgentId, AgentMetrics], task_names: list[str]) -> None:
    """Final greedy return per agent and task (mean and 95% CI over seeds), and both NMSEs."""
    rows = ["agent,task,final_return_mean,final_return_ci95,"
            "reward_prediction_nmse_random_mean,reward_prediction_nmse_on_policy_mean"]
    for agent, m in by_agent.items():
        final = m.final_return  # (seeds, tasks)
        mean, half = mean_ci(final, axis=0)
        nmse = [np.asarray(np.full_like(final, np.nan) if x is None else x).mean(0)
                for x in (m.measured.reward_prediction_nmse, m.measured.reward_prediction_nmse_on_policy)]
        for t, name in enumerate(task_names):
            rows.append(f"{agent.name},{name},{mean[t]:.3f},{half[t]:.3f},{nmse[0][t]:.4f},{nmse[1][t]:.4f}")
        rows.append(f"{agent.name},all,{final.mean(-1).mean():.3f},{mean_ci(final.mean(-1))[1]:.3f},"
                    f"{nmse[0].mean():.4f},{nmse[1].mean():.4f}")
    files.write_text(path, "\n".join(rows) + "\n")
