"""The tasks a user gives (``--goal``, ``--speed``, a JSON task file), checked before anything compiles.

A task file is a JSON list of at most 1000 tasks, each {"goal": [x, y]} (metres, where the env's
fingertip reaches), {"speed": [m1, m2]} or {"sum": [[weight, task], ...]} nested at most 16 deep;
numbers are JSON numbers (not strings or booleans), finite, and every effective coefficient, once
the sums are multiplied out, lies within +-1e3, so rewards stay far inside float32. An
``inputs.InputError`` is one line naming the file, the task index and the field.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from sfjax import tasks as tasks_lib
from sfjax.api.inputs import InputError
from sfjax.envs.base import Env

MAX_COEFFICIENT = 1e3
MAX_DEPTH = 16
MAX_TASKS = 1000
FLOAT32_MAX = float(np.finfo(np.float32).max)


def _show(value) -> str:
    """A short description of a JSON value that cannot recurse."""
    if isinstance(value, (list, dict)):
        return f"{'a list' if isinstance(value, list) else 'an object'} of {len(value)} entries"
    return json.dumps(value)[:40]


def _number(value, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{field} must be a number, got {_show(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond any float
        number = math.inf
    if not math.isfinite(number):
        raise InputError(f"{field} must be a finite number, got {_show(value)}")
    if abs(number) > FLOAT32_MAX:
        raise InputError(f"{field} does not fit a float32, got {number:g}")
    return number


def _pair(value, field: str, what: str) -> list[float]:
    if not isinstance(value, list) or len(value) != 2:
        raise InputError(f"{field} must hold 2 entries ({what}), got {_show(value)}")
    return [_number(v, f"{field}[{i}]") for i, v in enumerate(value)]


def check_reach(tasks: tasks_lib.Task, env: Env, field: str = "tasks") -> tasks_lib.Task:
    """``tasks`` (one task or a family) if each goal term of non-zero weight lies where the env's
    fingertip reaches (``Env.reach``, distances from the base), else InputError naming the first."""
    lo, hi = env.reach
    goals = np.asarray(tasks.goal, np.float64).reshape(-1, 2)
    radius = np.linalg.norm(goals, axis=-1)
    bad = np.flatnonzero((np.asarray(tasks.goal_weight).reshape(-1) != 0) & ~((lo <= radius) & (radius <= hi)))
    if bad.size:
        (x, y), r = goals[bad[0]], radius[bad[0]]
        raise InputError(f"{field}: goal ({x:g}, {y:g}) is out of reach: its distance {r:.3f} m from the shoulder "
                         f"lies outside [{lo:.3f}, {hi:.3f}] m")
    return tasks


def _spec(spec, field: str, depth: int, env: Env) -> tasks_lib.Task:
    if depth > MAX_DEPTH:
        raise InputError(f"{field} nests sums more than {MAX_DEPTH} deep")
    if not isinstance(spec, dict) or len(spec) != 1:
        raise InputError(f"{field} must be an object with one key (goal, speed or sum), got {_show(spec)}")
    (kind, value), = spec.items()
    where = field if field == f"--{kind}" else f"{field}.{kind}"  # a flag (--goal, --speed) names itself
    try:
        if kind == "goal":
            return check_reach(tasks_lib.goal_task(*_pair(value, where, "a goal x, y in metres")), env, where)
        if kind == "speed":
            return tasks_lib.speed_task(*_pair(value, where, "a speed vector m1, m2"))
    except InputError:
        raise
    except ValueError as err:
        raise InputError(f"{where}: {err}")
    if kind == "sum":
        if not isinstance(value, list) or not value or not all(isinstance(t, list) and len(t) == 2 for t in value):
            raise InputError(f"{where} must be a non-empty list of [weight, task] pairs, got {_show(value)}")
        return tasks_lib.weighted_sum([(_number(w, f"{where}[{i}][0]"), _spec(t, f"{where}[{i}][1]", depth + 1, env))
                                       for i, (w, t) in enumerate(value)])
    raise InputError(f"{field} has unknown task kind {kind!r}; use goal, speed or sum")


def task_from_spec(spec, env: Env, field: str = "task") -> tasks_lib.Task:
    """A Task of ``env`` from its JSON form, its goals in reach, its effective coefficients bounded."""
    task = _spec(spec, field, 0, env)
    coefficients = np.concatenate([np.asarray(task.goal_weight, np.float64), np.asarray(task.speed, np.float64)])
    if not np.all(np.abs(coefficients) <= MAX_COEFFICIENT):  # also catches what overflowed float32
        raise InputError(f"{field}: its effective coefficients, sums multiplied out, must lie within "
                         f"+-{MAX_COEFFICIENT:g}, got up to {np.abs(coefficients).max():.3g}")
    return task


def _reject(constant: str):
    raise ValueError(f"{constant} is not a JSON number")


def json_error(err: json.JSONDecodeError) -> str:
    """Where and what, in one line: the line and column, the problem (a trailing comma named as
    such), and the line's text."""
    before = err.doc[:err.pos].rstrip()
    what = err.msg
    if before.endswith(",") and err.doc[err.pos:err.pos + 1] in ("]", "}"):
        what = f"a trailing comma before '{err.doc[err.pos]}' (JSON allows none)"
    line = err.doc.splitlines()[err.lineno - 1].strip() if err.doc.strip() else ""
    shown = line if len(line) <= 80 else line[max(0, err.colno - 40):][:80]
    return f"line {err.lineno}, column {err.colno}: {what}" + (f": {shown}" if shown else "")


def tasks_from_text(text: str, source: str, env: Env) -> list[tuple[tasks_lib.Task, str]]:
    """(task, name) for each task of a JSON list of tasks; ``source`` names it in errors and names."""
    try:
        specs = json.loads(text, parse_constant=_reject)
    except RecursionError:
        raise InputError(f"task file {source} nests too deep for the JSON reader (sums nest at most {MAX_DEPTH} deep)")
    except json.JSONDecodeError as err:
        raise InputError(f"cannot read task file {source}: {json_error(err)}")
    except ValueError as err:
        raise InputError(f"cannot read task file {source}: {str(err).splitlines()[0]}")
    if not isinstance(specs, list) or not 1 <= len(specs) <= MAX_TASKS:
        raise InputError(f"task file {source} must hold a JSON list of 1 to {MAX_TASKS} tasks")
    out = []
    for i, spec in enumerate(specs):
        try:
            out.append((task_from_spec(spec, env), f"{pathlib.Path(source).stem}[{i}]"))
        except InputError as err:
            raise InputError(f"task {i} of {source}: {err}")
    return out


def tasks_from_file(path: pathlib.Path, env: Env) -> list[tuple[tasks_lib.Task, str]]:
    try:
        text = pathlib.Path(path).read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read task file {path}: {err}")
    return tasks_from_text(text, str(path), env)
