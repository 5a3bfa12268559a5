"""The env value: what the learner and the tasks read of a domain, passed in, never imported.

A domain is its pure ``reset(key) -> state`` and ``step(state, action) -> state`` (a state is
any pytree with an ``obs`` field), the sizes the networks need, and the state quantities tasks
reward. A domain whose dynamics are data (the Reacher's arm) also gives them (``dynamics``), envs
of one shape with other dynamics (``edit``), and ``reset(key, dynamics)``, whose state steps in
those dynamics: so one program vmaps over dynamics as it does over seeds.
``sfjax.envs.reacher.ENV`` is the Reacher's; a test steps a stub of another shape. Only the
command line and the Python API's defaults name the Reacher: every driver takes the env.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity: a static argument of jit
class Env:
    reset: Callable[[jax.Array], Any]
    step: Callable[[Any, jax.Array], Any]  # action: an index into the discrete action table
    num_actions: int
    obs_dim: int
    episode_length: int  # actions per episode; episodes never terminate
    fingertip: Callable[[jax.Array], jax.Array]  # obs (..., obs_dim) -> the point goals reward (..., 2)
    joint_velocity: Callable[[jax.Array], jax.Array]  # obs -> the velocities speed tasks reward (..., 2)
    link_lengths: tuple[float, ...] = ()  # for drawing the arm
    reach: tuple[float, float] = (0.0, math.inf)  # the fingertip's distances from the base: where goals may lie
    actions: tuple[tuple[float, ...], ...] = ()  # each discrete action's controls, for labels
    # the goal families, each (name, radius m, goals, first goal's angle in degrees): a ring of goals
    # around the base (``sfjax.tasks.family``); "library" is the skill library's
    goal_rings: tuple[tuple[str, float, int, float], ...] = ()
    state_names: tuple[str, ...] = ()  # each observation variable's name, for plots
    state_ranges: tuple[tuple[float, float], ...] = ()  # each observation variable's range, for plots that sweep it
    name: str = ""  # what run folders add to their names for this env ("": the default one)
    arm: dict | None = None  # what a run records of its arm (``arm_models.record``); None: not an arm sfjax builds
    dynamics: Any = None  # the data its step reads (the Reacher: its ``Arm``), or None: not data
    edit: Callable[..., "Env"] | None = None  # edit(**edits): this env with arm edits over its own


def reset(env: Env, key: jax.Array, dynamics: Any = None) -> Any:
    """``env.reset(key)``, in ``dynamics`` (another ``Env.dynamics`` of its shape) where given."""
    return env.reset(key) if dynamics is None else env.reset(key, dynamics)
