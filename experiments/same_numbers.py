"""Do two source trees give the same numbers, bit for bit? Runs the main job, a tiny protocol, a
sweep with its transfer and README's API example with one tree's code, and records every number
they wrote; a second call compares two such records.

Usage:
    python experiments/same_numbers.py run TREE OUT      # TREE's sfjax (on PYTHONPATH), outputs in OUT
    python experiments/same_numbers.py compare OUT_A OUT_B
    python experiments/same_numbers.py record OUT        # record OUT's files again (numbers.json)

Recorded: every array of every metrics.json and curves.npz (curves, losses, measurements; timings
and provenance left out; a curves.npz's "AGENT/FIELD" recorded as its metrics.json's "AGENT.FIELD",
where sfjax wrote them before curves.npz) and figures.json, every CSV the runs wrote, and the API
example's returns. Only the standard library and numpy are used, so a file format that changes
between the trees shows as a difference rather than a crash.
"""

from __future__ import annotations

import csv
import json
import os
import pathlib
import subprocess
import sys
import time

JOBS = {
    "library": ["library", "--no-video", "--progress", "off"],
    "protocol": ["protocol", "--preset", "tiny", "--progress", "off"],
    "sweep": ["sweep", "--preset", "tiny", "--set", "lambda_aux=0,0.1", "--then", "transfer", "--family", "speed",
              "--progress", "off"],
}
API = """
import inspect, json, sys
from sfjax import api, tasks
library = api.train_library(["representation"], seeds=2, steps=3_000, out=sys.argv[1], progress=False)
new_tasks = tasks.stack([tasks.goal_task(0.1, 0.08), tasks.speed_task(1.0, 1.0)])
in_memory = {"out": None} if "out" in inspect.signature(api.transfer).parameters else {}  # as the API before it kept it
result = api.transfer(library, new_tasks, steps=2_000, baselines=False, progress=False, **in_memory)
json.dump({"returns": {a: r.tolist() for a, r in result.returns().items()},
           "eval_return": {str(a): m.eval_return.tolist() for a, m in result.metrics.items()}}, open(sys.argv[2], "w"))
"""
NOT_NUMBERS = {"provenance", "digest", "wall_s", "first_chunk_s", "compile_s", "compiles", "agent_steps_per_s", "resumed", "library",
               "library_digest", "task_vectors", "arm", "library_arm",  # the tasks' and arms' own numbers are inputs
               "final_return"}  # a metrics.json's copy of its curves' last evaluation
TIMED_COLUMNS = ("wall", "_s")  # CSV columns of times, which differ run to run


def _numbers(data, prefix: str = "") -> dict:
    """Every number of a JSON tree by its dotted path, timings and provenance left out."""
    if isinstance(data, dict):
        return {k: v for key, sub in data.items() if key not in NOT_NUMBERS
                for k, v in _numbers(sub, f"{prefix}.{key}" if prefix else key).items()}
    if isinstance(data, list):
        return {k: v for i, sub in enumerate(data) for k, v in _numbers(sub, f"{prefix}[{i}]").items()}
    return {prefix: data} if isinstance(data, (int, float)) and not isinstance(data, bool) else {}


def _csv_cells(path: pathlib.Path) -> dict:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {f"{i}.{col}": value for i, row in enumerate(rows) for col, value in row.items()
            if not any(col.endswith(t) for t in TIMED_COLUMNS)}


def _exact(data: dict) -> dict:
    """A metrics.json's entries with the arrays it wrote as float32's shortest decimals read as
    the float32 values they are (where sfjax wrote them so)."""
    import numpy as np

    exact = lambda entry: {k: np.asarray(v, np.float32).astype(np.float64).tolist() if k in entry["float32"] else v
                           for k, v in entry.items()}
    return {k: exact(v) if isinstance(v, dict) and "float32" in v else v for k, v in data.items()}


def record(out: pathlib.Path) -> dict:
    found = {}
    for path in sorted(out.rglob("*")):
        rel = str(path.relative_to(out))
        if "/state" in f"/{rel}" or path.name.startswith("."):
            continue
        if path.name in ("metrics.json", "figures.json", "api.json"):
            found.setdefault(rel, {}).update(_numbers(_exact(json.loads(path.read_text()))))
        elif path.suffix == ".npz":
            import numpy as np

            with np.load(path) as arrays:
                curves = {k.replace("/", "."): arrays[k].tolist() for k in arrays.files}
            found.setdefault(str(path.with_name("metrics.json").relative_to(out)), {}).update(_numbers(curves))
        elif path.suffix == ".csv":
            found[rel] = _csv_cells(path)
    return found


def run(tree: pathlib.Path, out: pathlib.Path) -> int:
    env = {**os.environ, "PYTHONPATH": str(tree.absolute()), "JAX_COMPILATION_CACHE_DIR": str(out / "xla")}
    out.mkdir(parents=True, exist_ok=True)
    where = subprocess.run([sys.executable, "-c", "import sfjax; print(sfjax.__file__)"], env=env, cwd=out,
                           capture_output=True, text=True, check=True).stdout.strip()
    print(f"sfjax from {where}", flush=True)
    times = {}
    for name, args in JOBS.items():
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "sfjax.run", *args, "--out", str(out / name)], env=env, cwd=out, check=True)
        times[name] = time.perf_counter() - start
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", API, str(out / "api"), str(out / "api" / "api.json")], env=env, cwd=out,
                   check=True)
    times["api"] = time.perf_counter() - start
    numbers = record(out)
    (out / "numbers.json").write_text(json.dumps({"sfjax": where, "seconds": times, "numbers": numbers}))
    print(f"{sum(map(len, numbers.values()))} numbers in {len(numbers)} files; seconds {times}")
    return 0


def compare(a: pathlib.Path, b: pathlib.Path) -> int:
    left, right = (json.loads((p / "numbers.json").read_text())["numbers"] for p in (a, b))
    bad = []
    for f in sorted(set(left) | set(right)):
        if f not in left or f not in right:
            bad.append(f"{f}: only in {a if f in left else b}")
            continue
        diff = [k for k in sorted(set(left[f]) | set(right[f])) if left[f].get(k) != right[f].get(k)]
        if diff:
            bad.append(f"{f}: {len(diff)} values differ, first {diff[0]}: {left[f].get(diff[0])} against "
                       f"{right[f].get(diff[0])}")
    total = sum(map(len, left.values()))
    print("\n".join(bad) if bad else f"identical: {total} numbers in {len(left)} files, bit for bit")
    return 1 if bad else 0


def rerecord(out: pathlib.Path) -> int:
    saved = json.loads((out / "numbers.json").read_text())
    (out / "numbers.json").write_text(json.dumps({**saved, "numbers": record(out)}))
    return 0


if __name__ == "__main__":
    if sys.argv[1] == "record":
        sys.exit(rerecord(pathlib.Path(sys.argv[2])))
    command, first, second = sys.argv[1], pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3])
    sys.exit({"run": run, "compare": compare}[command](first, second))
