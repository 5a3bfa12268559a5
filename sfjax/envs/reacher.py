"""Discrete-action MuJoCo Reacher as pure functions on MJX.

The model is gymnasium's Reacher-v5 arm (``reacher.xml`` beside this file) without the target:
two links (0.1 m and 0.11 m to the fingertip), gear 200, damping 1, armature 1, RK4 at
dt = 0.01, two physics substeps per action, elbow limited to +-3 rad.

Solver: one Newton iteration with four line-search iterations instead of MuJoCo's default 100.
The only constraint is the elbow limit, so one iteration converges: one action from the same
state lands within 1e-5 m of the default solver's fingertip (``tests/test_reacher.py``) at a
fraction of the cost (README, "Speed of the step"). Euler would be 5x cheaper but moves the
fingertip by centimetres per action (``../shared/NOTES.md``), so we keep RK4.
"""

from __future__ import annotations

import contextlib
import functools
import io
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from sfjax.envs.base import Env

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints "Failed to import warp" without its optional GPU backend
    from mujoco import mjx

XML_PATH = pathlib.Path(__file__).with_name("reacher.xml")
SUBSTEPS = 2
EPISODE_LENGTH = 100  # actions per episode; episodes never terminate
LINK_LENGTHS = (0.1, 0.11)  # shoulder to elbow, elbow to fingertip (m)
REACH = sum(LINK_LENGTHS)
ELBOW_LIMIT = 3.0
OBS_DIM = 4
VELOCITY_SCALE = 10.0  # observations hold joint velocities divided by this

# The 9 torque pairs: no-op first, then counter-clockwise in torque space from (+1, 0).
# This order makes the paper's a_2 = [1, 1] and a_6 = [-1, -1] (its Section 5.5).
ACTIONS = np.array(
    [[0, 0], [1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]],
    dtype=np.float32,
)
NUM_ACTIONS = len(ACTIONS)


@struct.dataclass
class State:
    data: mjx.Data
    obs: jax.Array  # [theta1 wrapped to [-pi, pi), theta2, dtheta1 / 10, dtheta2 / 10]


@functools.cache
def mj_model() -> mujoco.MjModel:
    """The native MuJoCo model (for reference loops and tests)."""
    return mujoco.MjModel.from_xml_path(str(XML_PATH))


def make_model(**options) -> mjx.Model:
    """The MJX model with MuJoCo ``opt`` fields overridden (``iterations=100``, ...), for probes."""
    model = mujoco.MjModel.from_xml_path(str(XML_PATH))
    for name, value in options.items():
        setattr(model.opt, name, value)
    # Built outside any trace: a cached model must hold concrete arrays, not a jit's tracers.
    with jax.ensure_compile_time_eval():
        return mjx.put_model(model)


@functools.cache
def mjx_model() -> mjx.Model:
    return make_model()


def wrap_angle(x: jax.Array) -> jax.Array:
    return (x + jnp.pi) % (2 * jnp.pi) - jnp.pi


def observe(qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    return jnp.concatenate([wrap_angle(qpos[:1]), qpos[1:2], qvel / VELOCITY_SCALE])


def fingertip_from_obs(obs: jax.Array) -> jax.Array:
    """Fingertip (x, y) in metres from the joint angles of an observation (forward kinematics)."""
    l1, l2 = LINK_LENGTHS
    t1, t12 = obs[..., 0], obs[..., 0] + obs[..., 1]
    return jnp.stack([l1 * jnp.cos(t1) + l2 * jnp.cos(t12), l1 * jnp.sin(t1) + l2 * jnp.sin(t12)], -1)


def fingertip(state: State) -> jax.Array:
    return fingertip_from_obs(state.obs)


@jax.jit  # its output then matches step's exactly (committed arrays), so step compiles once
def make_state(qpos: jax.Array, qvel: jax.Array) -> State:
    """A State at the given joint positions (rad) and velocities (rad/s)."""
    qpos = jnp.asarray(qpos, jnp.float32)
    qvel = jnp.asarray(qvel, jnp.float32)
    data = mjx.make_data(mjx_model()).replace(qpos=qpos, qvel=qvel)
    return State(data=data, obs=observe(qpos, qvel))


def reset(key: jax.Array) -> State:
    """theta1 ~ U(-pi, pi), theta2 ~ U(-pi/2, pi/2), zero velocity (the issue's start state)."""
    k1, k2 = jax.random.split(key)
    qpos = jnp.stack(
        [jax.random.uniform(k1, (), minval=-jnp.pi, maxval=jnp.pi),
         jax.random.uniform(k2, (), minval=-jnp.pi / 2, maxval=jnp.pi / 2)]
    )
    return make_state(qpos, jnp.zeros(2))


def joint_velocity(obs: jax.Array) -> jax.Array:
    """dtheta / 10 of both joints, as observed."""
    return obs[..., 2:4]


def step(state: State, action: jax.Array, model: mjx.Model | None = None, unroll: int | bool = False) -> State:
    """Apply discrete action ``action`` (index into ACTIONS) for SUBSTEPS physics steps.

    ``model`` (default: ours, closed over as a constant) and ``unroll`` let probes time the real
    step under other settings.
    """
    model = mjx_model() if model is None else model
    data = state.data.replace(ctrl=jnp.asarray(ACTIONS)[action])
    # a loop rather than an unrolled pair: half the code for XLA to compile
    data = jax.lax.fori_loop(0, SUBSTEPS, lambda _, d: mjx.step(model, d), data, unroll=unroll)
    return State(data=data, obs=observe(data.qpos, data.qvel))


# The env value's step is jitted: traced inside a program it is one call whose jaxpr, and its
# batching under vmap, JAX caches, so the many programs and rollouts that step the Reacher trace
# MJX once per batching pattern, not once each (a rollout's trace: ~7 s -> 0.1 s on the CPU).
ENV = Env(reset=reset, step=jax.jit(step), num_actions=NUM_ACTIONS, obs_dim=OBS_DIM, episode_length=EPISODE_LENGTH,
          fingertip=fingertip_from_obs, joint_velocity=joint_velocity, link_lengths=LINK_LENGTHS)
