"""Summaries of runs: means with 95% confidence intervals over seeds, CSV and JSON files."""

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

import numpy as np
from scipy import stats

from sfjax import rundir


PACKAGES = ("jax", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint")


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


def source_digest(package: pathlib.Path = pathlib.Path(__file__).parent) -> str:
    """A digest of the package's Python sources (paths and contents): names the code that ran
    where the commit cannot, as on a copied tree whose git metadata lags."""
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]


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
            "commit": commit(), "source": source_digest(), "versions": {p: version(p) for p in PACKAGES},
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
    rundir.write_json(path, to_jsonable(data))


def write_eval_csv(path: pathlib.Path, by_agent: dict[str, dict], task_names: list[str]) -> None:
    """One row per agent, seed, evaluation step and task: greedy and random-agent returns."""
    with rundir.replaced(path) as tmp, tmp.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["agent", "seed", "step", "task", "greedy_return", "random_return"])
        for agent, m in by_agent.items():
            greedy, rand = np.asarray(m["eval_return"]), np.asarray(m["random_return"])
            for seed in range(greedy.shape[0]):
                for e, step in enumerate(m["eval_steps"]):
                    for t, name in enumerate(task_names):
                        out.writerow([agent, seed, int(step), name, f"{greedy[seed, e, t]:.4f}", f"{rand[seed, e, t]:.4f}"])


def write_final_table(path: pathlib.Path, by_agent: dict, task_names: list[str]) -> None:
    """Final greedy return per agent and task (mean and 95% CI over seeds), and both NMSEs."""
    rows = ["agent,task,final_return_mean,final_return_ci95,"
            "reward_prediction_nmse_random_mean,reward_prediction_nmse_on_policy_mean"]
    for agent, m in by_agent.items():
        final = np.asarray(m["eval_return"])[:, -1, :]  # (seeds, tasks)
        mean, half = mean_ci(final, axis=0)
        nmse = [np.asarray(m.get(k, np.full_like(final, np.nan))).mean(0)
                for k in ("reward_prediction_nmse", "reward_prediction_nmse_on_policy")]
        for t, name in enumerate(task_names):
            rows.append(f"{agent},{name},{mean[t]:.3f},{half[t]:.3f},{nmse[0][t]:.4f},{nmse[1][t]:.4f}")
        rows.append(f"{agent},all,{final.mean(-1).mean():.3f},{mean_ci(final.mean(-1))[1]:.3f},"
                    f"{nmse[0].mean():.4f},{nmse[1].mean():.4f}")
    rundir.write_text(path, "\n".join(rows) + "\n")
