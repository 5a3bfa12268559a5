"""Tasks as data: a reward is a small array, so tasks vmap and a family is a stacked Task.

A Task is a weighted sum of goal-reaching terms plus one speed term:

    r(s, a, s') = sum_k c_k * (1 - ||g_k - tip(s')||_2) + sum_j m_j * dtheta_j(s') / 10

where tip and dtheta / 10 are read from s' by the env value (``Env.fingertip`` and
``Env.joint_velocity``), so a reward needs the env it is computed in, and whether a goal can be
reached is the env's question (``Env.reach``, checked by ``sfjax.api.task_inputs.check_reach``).
A family of goal tasks is the env's too (``Env.goal_rings``: where its goals lie); the speed
family is every speed vector of -1, 0 and 1 per joint but (0, 0).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sfjax.envs.base import Env



@struct.dataclass
class Task:
    goal_weight: jax.Array  # (..., G)
    goal: jax.Array  # (..., G, 2)
    speed: jax.Array  # (..., 2)

    @property
    def num_goal_terms(self) -> int:
        return self.goal_weight.shape[-1]


def _finite(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def goal_task(x: float, y: float) -> Task:
    g = _finite("goal", [x, y])
    if g.shape != (2,):
        raise ValueError(f"a goal has 2 coordinates, got {g.shape}")
    return Task(jnp.ones(1), jnp.asarray(g[None], jnp.float32), jnp.zeros(2))


def speed_task(m1: float, m2: float) -> Task:
    m = _finite("speed vector", [m1, m2])
    return Task(jnp.zeros(0), jnp.zeros((0, 2)), jnp.asarray(m, jnp.float32))


def weighted_sum(terms: Sequence[tuple[float, Task]]) -> Task:
    """sum_i c_i * r_i as one Task."""
    if not terms:
        raise ValueError("a weighted sum needs at least one task")
    coef = _finite("weights", [c for c, _ in terms])
    return Task(
        goal_weight=jnp.concatenate([c * t.goal_weight for c, (_, t) in zip(coef, terms)]),
        goal=jnp.concatenate([t.goal for _, t in terms]),
        speed=sum(c * t.speed for c, (_, t) in zip(coef, terms)),
    )


def with_goal_terms(tasks: Task, g: int) -> Task:
    """``tasks`` (one task or a family) with g goal terms, the added ones of zero weight: the same
    rewards (to float32 rounding: XLA may sum the terms in another order), in the shape of families
    with more goal terms, so that their programs are one."""
    extra = g - tasks.num_goal_terms
    if extra < 0:
        raise ValueError(f"tasks with {tasks.num_goal_terms} goal terms cannot have {g}")
    lead = [(0, 0)] * (tasks.goal_weight.ndim - 1)
    return Task(jnp.pad(tasks.goal_weight, [*lead, (0, extra)]), jnp.pad(tasks.goal, [*lead, (0, extra), (0, 0)]),
                tasks.speed)


def stack(tasks: Sequence[Task]) -> Task:
    """A family: tasks stacked on a leading axis, goal terms padded with zero weight."""
    g = max(t.num_goal_terms for t in tasks)
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[with_goal_terms(t, g) for t in tasks])


def _ring(radius: float, n: int, offset_deg: float) -> list[Task]:
    angles = np.deg2rad(offset_deg + 360.0 * np.arange(n) / n)
    return [goal_task(radius * math.cos(a), radius * math.sin(a)) for a in angles]


SPEED_VECTORS = [(m1, m2) for m1 in (-1, 0, 1) for m2 in (-1, 0, 1) if (m1, m2) != (0, 0)]


def families(env: Env) -> tuple[str, ...]:
    """The families of ``env``: its goal rings' ("library", "goal" for the Reacher), then "speed"."""
    return (*(name for name, *_ in env.goal_rings), "speed")


def family(name: str, env: Env) -> Task:
    """The family ``name`` of ``env`` (``families``)."""
    rings = {ring: geometry for ring, *geometry in env.goal_rings}
    if name in rings:
        return stack(_ring(*rings[name]))
    if name == "speed":
        return stack([speed_task(*m) for m in SPEED_VECTORS])
    raise ValueError(f"unknown task family {name!r}; choose one of {', '.join(families(env))}")


class TaskSet(NamedTuple):
    """Tasks to act on, named: ``name`` for the run folder, ``names`` one per task for tables."""

    name: str
    tasks: Task
    names: list[str]


def custom(family: Task, names: list[str]) -> TaskSet:
    """A family of one's own, named after its tasks' digest: other tasks (a corrected task file,
    say) make a run folder of their own."""
    return TaskSet(f"custom-{digest(family)}", family, names)


def named_family(name: str, env: Env) -> TaskSet:
    fam = family(name, env)
    return TaskSet(name, fam, [f"{name}{i}" for i in range(num_tasks(fam))])


def digest(tasks: Task) -> str:
    """Six hex digits that tell task families apart (for run folder names)."""
    data = b"".join(np.ascontiguousarray(np.asarray(x, np.float32)).tobytes() for x in jax.tree.leaves(tasks))
    return hashlib.sha1(data).hexdigest()[:6]


def num_tasks(tasks: Task) -> int:
    return tasks.speed.shape[0]


def shape(tasks: Task) -> tuple:
    """The shapes of a task's or family's arrays: tasks of one shape share compiled functions."""
    return tuple(np.shape(x) for x in jax.tree.leaves(tasks))


def reward(task: Task, next_obs: jax.Array, env: Env) -> jax.Array:
    """r(s, a, s') of one task; every term depends on s' alone, through the env's quantities."""
    dist = jnp.linalg.norm(task.goal - env.fingertip(next_obs), axis=-1)
    return jnp.sum(task.goal_weight * (1.0 - dist)) + jnp.dot(task.speed, env.joint_velocity(next_obs))


def rewards(tasks: Task, next_obs: jax.Array, env: Env) -> jax.Array:
    """Rewards of every task of a family at one next observation: shape (num_tasks,)."""
    return jax.vmap(reward, (0, None, None))(tasks, next_obs, env)


def to_json(family: Task) -> dict:
    return {k: np.asarray(v).tolist() for k, v in dataclasses.asdict(family).items()}


def from_json(data: dict) -> Task:
    fields = {k: np.asarray(v, np.float32) for k, v in data.items()}
    # JSON keeps no shape of an empty list: tasks without goal terms come back as (..., 0)
    fields["goal"] = fields["goal"].reshape(*fields["goal_weight"].shape, 2)
    return Task(**fields)
