"""Every user value checked in one place, before anything compiles; the command line calls these.

Ranges (the CLI's --help repeats them): --d in [1, 1024], --seeds in [1, 10000], --steps a
multiple of the episode length up to 10M, agent names known and unique. A task file is a JSON
list of at most 1000 tasks, each {"goal": [x, y]} (metres, inside the reachable annulus),
{"speed": [m1, m2]} or {"sum": [[weight, task], ...]} nested at most 16 deep; numbers are JSON
numbers (not strings or booleans), finite, and every effective coefficient, once the sums are
multiplied out, lies within +-1e3, so rewards stay far inside float32. An ``InputError`` is one
line naming the file, the task index and the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.envs.base import Env

RANGES = {"d": (1, 1024), "seeds": (1, 10_000), "steps": (1, 10_000_000), "first-seed": (0, 1_000_000)}
# Config fields --set may not change: each has a flag of its own, or is set by the agent or phase
NOT_SETTABLE = {"d": "--d", "steps": "--steps", "train": "the phase", **dict.fromkeys(config.AGENTS["reward"], "--agents")}
# a transfer keeps its library's networks, and sets w's fit with its own flags
TRANSFER_NOT_SETTABLE = {**NOT_SETTABLE, "d": "the library", "hidden": "the library", "aux_hidden": "the library",
                         "w_fit": "--w-fit", "w_learning_rate": "--w-lr"}
MAX_COEFFICIENT = 1e3
MAX_DEPTH = 16
MAX_TASKS = 1000
FLOAT32_MAX = float(np.finfo(np.float32).max)


class InputError(ValueError):
    """A user value out of its documented range or of the wrong type; the message is one line."""


def count(name: str, value) -> int:
    """An integer flag within RANGES[name]."""
    lo, hi = RANGES[name]
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"--{name} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise InputError(f"--{name} must lie in [{lo}, {hi}], got {value}")
    return value


def steps_and_cadence(steps: int, eval_every: int, episode_length: int) -> tuple[int, int]:
    """``steps`` (whole episodes, within RANGES) and the largest evaluation period up to
    ``eval_every`` that divides it."""
    count("steps", steps)
    if steps % episode_length:
        raise InputError(f"--steps must be a multiple of the episode length {episode_length}, got {steps}")
    while steps % eval_every:
        eval_every -= episode_length
    return steps, eval_every


def library_config(preset: str, d: int, steps: int | None, fields: dict, episode_length: int) -> config.Config:
    """A library's Config: the preset's fields (``config.PRESETS``), then ``fields``, then d and
    ``steps`` (the preset's unless given) with the evaluation period that divides them."""
    if preset not in config.PRESETS:
        raise InputError(f"unknown preset {preset!r}; choose from {', '.join(config.PRESETS)}")
    fields = {**config.PRESETS[preset].library, **fields}
    default_steps = fields.pop("steps", config.Config.steps)
    steps, eval_every = steps_and_cadence(steps or default_steps, fields.pop("eval_every", config.Config.eval_every),
                                          episode_length)
    try:
        return config.Config(**{**fields, "d": count("d", d), "steps": steps, "eval_every": eval_every})
    except ValueError as err:
        raise InputError(str(err))


TRANSFER_RANDOM_STEPS = 1_000  # a transfer's buffer fills with this many random steps first


def transfer_steps(steps: int) -> int:
    """A transfer's steps: a multiple of TRANSFER_RANDOM_STEPS above it (its evaluation period)."""
    count("steps", steps)
    if steps <= TRANSFER_RANDOM_STEPS or steps % TRANSFER_RANDOM_STEPS:
        raise InputError(f"transfer steps must be a multiple of {TRANSFER_RANDOM_STEPS} above {TRANSFER_RANDOM_STEPS} "
                         f"({TRANSFER_RANDOM_STEPS} random steps come first), got {steps}")
    return steps


def settable(name: str, not_settable: dict = NOT_SETTABLE, where: str = "--set ") -> str:
    """``name`` if it is a Config field that may be set (``where`` prefixes the error)."""
    fields = {f.name for f in dataclasses.fields(config.Config)}
    if name in not_settable:
        raise InputError(f"{where}{name}: set it with {not_settable[name]}")
    if name not in fields:
        raise InputError(f"{where}{name}: no such config field; fields: {', '.join(sorted(fields - set(not_settable)))}")
    return name


def config_overrides(pairs: list[str], not_settable: dict = NOT_SETTABLE) -> dict:
    """``--set NAME=VALUE`` pairs as {field: value}, each a Config field typed as the field is;
    Config's own validation then checks the values together."""
    fields = {f.name: f.type for f in dataclasses.fields(config.Config)}
    parse = {"int": int, "float": float, "str": str}
    out = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        name = name.strip()
        if not sep:
            raise InputError(f"--set needs NAME=VALUE, got {pair!r}")
        kind = fields[settable(name, not_settable)].removesuffix(" | None")
        try:
            value = parse[kind](text.strip())
        except ValueError:
            raise InputError(f"--set {name}={text}: {kind} expected")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"--set {name}={text}: must be finite")
        out[name] = value
    return out


def transfer_overrides(library_configs, fields: dict, where: str = "--set ") -> dict:
    """``fields``, Config fields set on every transferring agent, checked: each one a transfer may
    set, their values ones that Config takes for every library config."""
    for name in fields:
        settable(name, TRANSFER_NOT_SETTABLE, where)
    try:
        for cfg in library_configs:
            dataclasses.replace(cfg, **fields)
    except ValueError as err:
        raise InputError(str(err))
    return fields


def agent_names(text: str) -> list[str]:
    """Comma-separated agent names, or "all"; each known, none twice."""
    names = list(config.AGENTS) if text == "all" else [a.strip() for a in text.split(",")]
    unknown = [a for a in names if a not in config.AGENTS]
    if unknown or not names:
        raise InputError(f"unknown agent {', '.join(unknown) or '(none)'}; choose from {', '.join(config.AGENTS)} or all")
    twice = sorted({a for a in names if names.count(a) > 1})
    if twice:
        raise InputError(f"agent {', '.join(twice)} is named more than once in --agents")
    return names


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
