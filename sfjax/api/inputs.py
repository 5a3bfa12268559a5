"""Every user value checked before anything compiles; the command line and the API call these
(the tasks a user gives, in flags or JSON files: ``sfjax.api.task_inputs``).

Ranges (the CLI's --help repeats them): --d in [1, 1024], --seeds in [1, 10000], --steps a
multiple of the episode length up to 10M, agent names known and unique, --set fields that exist
and may be set. An ``InputError`` is one line.
"""

from __future__ import annotations

import dataclasses
import math
import sys

from sfjax import config
from sfjax.envs import arm_models, reacher
from sfjax.envs.base import Env
from sfjax.storage import live_curves

RANGES = {"d": (1, 1024), "seeds": (1, 10_000), "steps": (1, 10_000_000), "first-seed": (0, 1_000_000)}
# Config fields --set may not change: each has a flag of its own, or is set by the agent or phase
NOT_SETTABLE = {"d": "--d", "steps": "--steps", "train": "the phase",
                **dict.fromkeys(config.AGENTS["reward"], "--agents, each agent its own (sweep --set varies it)")}
# a transfer keeps its library's networks, and sets w's fit with its own flags
TRANSFER_NOT_SETTABLE = {**NOT_SETTABLE, "d": "the library", "hidden": "the library", "aux_hidden": "the library",
                         "w_fit": "--w-fit", "w_learning_rate": "--w-lr"}


class InputError(ValueError):
    """A user value out of its documented range or of the wrong type; the message is one line."""


class UsageError(InputError):
    """Arguments that cannot run as given (options that conflict, a run folder in the way)."""


def preset(name: str) -> config.Preset:
    """The preset of that name (``config.PRESETS``)."""
    if name not in config.PRESETS:
        raise InputError(f"unknown preset {name!r}; choose from {', '.join(config.PRESETS)}")
    return config.PRESETS[name]


def log_kind(log: str) -> str:
    """Where live curves go (``storage.live_curves.LOGS``)."""
    try:
        return live_curves.check_log(log)
    except ValueError as err:
        raise InputError(str(err)) from None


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
    fields = {**globals()["preset"](preset).library, **fields}
    default_steps = fields.pop("steps", config.Config.steps)
    steps, eval_every = steps_and_cadence(steps or default_steps, fields.pop("eval_every", config.Config.eval_every),
                                          episode_length)
    try:
        return config.Config(**{**fields, "d": count("d", d), "steps": steps, "eval_every": eval_every})
    except ValueError as err:
        raise InputError(str(err))


def warn_if_nothing_learns(configs) -> None:
    """A warning line for configs whose every step comes before learning starts: the agents act at
    random and learn nothing, though the run ends with returns like any other."""
    idle = sorted({(c.steps, c.learning_starts) for c in configs if c.steps <= c.learning_starts})
    for steps, starts in idle:
        print(f"sfjax: warning: {steps} steps are not above learning_starts ({starts}): the agents act at random and "
              f"learn nothing; pass more --steps (or --set learning_starts=N)", file=sys.stderr, flush=True)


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


def check_fields(function: str, fields: dict, not_settable: dict = NOT_SETTABLE) -> dict:
    """Config fields passed to the API's ``function`` as keywords: a TypeError for a keyword that
    is no Config field (as Python's own for an unknown keyword), an InputError for one that may not
    be set there; Config then checks their values."""
    known = {f.name for f in dataclasses.fields(config.Config)}
    for name in fields:
        if name not in known:
            raise TypeError(f"{function}() got an unexpected keyword argument {name!r} (neither one of its "
                            f"arguments nor a Config field)")
        settable(name, not_settable)
    return fields


def _boolean(text: str) -> bool:
    if text.lower() not in ("true", "false"):
        raise ValueError(text)
    return text.lower() == "true"


def config_overrides(pairs: list[str], not_settable: dict = NOT_SETTABLE) -> dict:
    """``--set NAME=VALUE`` pairs as {field: value}, each a Config field typed as the field is;
    Config's own validation then checks the values together."""
    fields = {f.name: f.type for f in dataclasses.fields(config.Config)}
    parse = {"int": int, "float": float, "str": str, "bool": _boolean}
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
            raise InputError(f"--set {name}={text}: {'true or false' if kind == 'bool' else kind} expected")
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"--set {name}={text}: must be finite")
        out[name] = value
    return out


MAX_CELLS = 1000
# a sweep may set d and the loss weights too: each cell is a config of its own
SWEEP_NOT_SETTABLE = {"steps": "--steps", "train": "the phase", "features": "--agents", "w_fit": "a transfer's --w-fit",
                      "eval_every": "the preset (the cells' evaluations step together)",
                      "fast_compile": "the preset (the cells compile as one program)"}


def sweep_grid(pairs: list[str]) -> dict[str, list]:
    """``--set NAME=V1,V2,...`` pairs as the grid {field: [values]}, each value typed as its field
    (``check_grid`` then checks it)."""
    grid = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        name = name.strip()
        if not sep or not text.strip():
            raise InputError(f"--set needs NAME=V1,V2,..., got {pair!r}")
        if name in grid:
            raise InputError(f"--set {name} is given twice; list its values in one --set")
        grid[name] = [config_overrides([f"{name}={v}"], SWEEP_NOT_SETTABLE)[name] for v in text.split(",")]
    return check_grid(grid) if grid else grid  # an arm grid alone: the API checks both


def check_grid(grid: dict[str, list], arms: dict | None = None) -> dict[str, list]:
    """A sweep's grid {field: [values]}: fields a sweep may set, each with numbers or booleans, none
    listed twice, at most MAX_CELLS cells with the arm fields' ``arms`` (Config checks the values)."""
    if not grid and not arms:
        raise InputError("sweep needs at least one field to sweep: --set FIELD=V1,V2,... or --arm FIELD=V1,V2,...")
    for name, values in grid.items():
        settable(name, SWEEP_NOT_SETTABLE)
        if not isinstance(values, (list, tuple)) or not values:
            raise InputError(f"--set {name}: a sweep takes a list of values, got {values!r}")
        if any(not isinstance(v, (int, float)) for v in values):
            raise InputError(f"--set {name}: a sweep takes numbers or booleans, got {', '.join(map(str, values))}")
        if len(set(values)) != len(values):
            raise InputError(f"--set {name}: a value is listed twice in {', '.join(map(str, values))}")
    n = math.prod(len(v) for v in {**grid, **(arms or {})}.values())
    if n > MAX_CELLS:
        raise InputError(f"the grid has {n} cells, more than {MAX_CELLS}: sweep fewer values")
    return {name: list(values) for name, values in grid.items()}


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


def agent_names(agents: str | list[str]) -> list[str]:
    """Agent names, a list or comma-separated, or "all"; each known, none twice."""
    if isinstance(agents, str):
        agents = list(config.AGENTS) if agents == "all" else agents.split(",")
    names = [a.strip() for a in agents]
    unknown = [a for a in names if a not in config.AGENTS]
    if unknown or not names:
        raise InputError(f"unknown agent {', '.join(unknown) or '(none)'}; choose from {', '.join(config.AGENTS)} or all")
    twice = sorted({a for a in names if names.count(a) > 1})
    if twice:
        raise InputError(f"agent {', '.join(twice)} is named more than once in --agents")
    return names


def arm_edits(pairs: list[str]) -> dict:
    """``--arm FIELD=VALUE`` pairs as {field: value} (``sfjax.envs.arm_models.EDITS``), each checked."""
    edits = {}
    for pair in pairs:
        name, sep, text = (part.strip() for part in pair.partition("="))
        if not sep:
            raise InputError(f"--arm needs FIELD=VALUE, got {pair!r}")
        if name in edits:
            raise InputError(f"--arm {name} is given twice")
        try:
            edits[name] = float(text)
        except ValueError:
            raise InputError(f"--arm {name}={text}: a number expected") from None
    try:
        return arm_models.check_edits(edits)
    except ValueError as err:
        raise InputError(str(err)) from None


def random_arm(pairs: list[str], flag: str = "--random-arm") -> dict:
    """``--random-arm FIELD=V1,V2,...`` pairs (or a sweep's ``--arm`` grid) as {field: [values]},
    each value checked as an edit."""
    random = {}
    for pair in pairs:
        name, sep, text = (part.strip() for part in pair.partition("="))
        if not sep or name in random:
            raise InputError(f"{flag} needs FIELD=V1,V2,... once a field, got {pair!r}")
        try:
            random[name] = [float(v) for v in text.split(",")]
        except ValueError:
            raise InputError(f"{flag} {name}={text}: numbers expected") from None
    try:
        arm_models.check_random(random, flag)
    except ValueError as err:
        raise InputError(str(err)) from None
    return random


def sweep_arms(pairs: list[str]) -> tuple[dict, dict]:
    """A sweep's ``--arm`` pairs as (edits of every cell's arm: FIELD=VALUE, the arm fields of the
    grid: FIELD=V1,V2,...), each checked."""
    edits = arm_edits([p for p in pairs if "," not in p])
    arms = random_arm([p for p in pairs if "," in p], "--arm")
    if set(edits) & set(arms):
        raise InputError(f"--arm {', '.join(set(edits) & set(arms))} is given twice")
    return edits, arms


def check_arms(arms: dict | None) -> dict:
    """A sweep's arm fields {field: [values]}, each value checked (``sweep.cell_envs`` checks that
    the env's arm is one a sweep can vary)."""
    if not arms:
        return {}
    try:
        arm_models.check_random(arms, "--arm")
    except ValueError as err:
        raise InputError(str(err)) from None
    return {name: [float(v) for v in values] for name, values in arms.items()}


def arm_env(model=None, edits: dict | None = None, random: dict | None = None) -> Env:
    """The Reacher on the arm of ``model`` (an MJCF file; None: reacher.xml) with ``edits``, an
    episode's arm drawn from ``random``'s combinations where given; checked."""
    try:
        return reacher.make_env(model, random, **(edits or {}))
    except ValueError as err:
        raise InputError(str(err)) from None
