"""Discrete-action MuJoCo Reacher as pure functions on MJX.

The model is gymnasium's Reacher-v5 arm (``reacher.xml`` beside this file) without the target:
two links (0.1 m and 0.11 m to the fingertip), gear 200, damping 1, armature 1, RK4 at
dt = 0.01, two physics substeps per action, elbow limited to +-3 rad.

Constraint solve: the elbow limit is the model's only constraint, one row of MuJoCo's soft
constraint model, so the Gauss problem MuJoCo's solvers iterate on has a closed-form minimiser
(``exact_qacc``). The default step (``solver="exact"``) runs MJX's forward stages, solves that row
in closed form and integrates with MuJoCo's RK4 tableau: it lands where native MuJoCo's default
solver lands (``tests/test_physics.py``) and skips MJX's iterative solver, about half of an
action's kernels on a GPU (``results/kernels/``). ``solver="mjx"`` steps with ``mjx.step`` and the
model's solver options (one Newton iteration, four line searches in ``reacher.xml``), for probes
and comparisons. Euler would be 5x cheaper but moves the fingertip by centimetres per action
(``../shared/NOTES.md``), so we keep RK4.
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


def native_model(**options) -> mujoco.MjModel:
    """A fresh native MuJoCo model with ``opt`` fields overridden (``iterations=100``, ...)."""
    model = mujoco.MjModel.from_xml_path(str(XML_PATH))
    for name, value in options.items():
        setattr(model.opt, name, value)
    return model


@functools.cache
def mj_model() -> mujoco.MjModel:
    """The native MuJoCo model (for reference loops and tests)."""
    return native_model()


def make_model(**options) -> mjx.Model:
    """The MJX model with MuJoCo ``opt`` fields overridden (``iterations=100``, ...), for probes."""
    # Built outside any trace: a cached model must hold concrete arrays, not a jit's tracers.
    with jax.ensure_compile_time_eval():
        return mjx.put_model(native_model(**options))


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


def exact_qacc(model: mjx.Model, data: mjx.Data) -> jax.Array:
    """The constrained acceleration for a model whose only constraint is one joint-limit row.

    MuJoCo's solvers minimise 0.5 (a - a0)' M (a - a0) + 0.5 D min(J a - aref, 0)^2 over a, where a0
    is the unconstrained acceleration. With one row the minimiser is a = a0 + M^-1 J' f with the
    force f = D max(aref - J a0, 0) / (1 + D J M^-1 J'); an inactive row has J = 0 and aref = 0.
    """
    impl = data._impl  # MJX keeps the constraint rows and the mass matrix's factor here
    if impl.efc_J.shape[0] != 1 or mjx.is_sparse(model):
        raise ValueError(f"exact_qacc solves one constraint row with a dense mass matrix; this model has "
                         f"{impl.efc_J.shape[0]} rows (step with solver='mjx')")
    j, inv_r, aref = impl.efc_J[0], impl.efc_D[0], impl.efc_aref[0]
    minv_jt = jax.scipy.linalg.cho_solve((impl.qLD, False), j)
    force = inv_r * jnp.maximum(aref - j @ data.qacc_smooth, 0.0) / (1.0 + inv_r * (j @ minv_jt))
    return data.qacc_smooth + minv_jt * force


def _forward(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    """``mjx.forward`` with the constraint solved by ``exact_qacc`` instead of MJX's solver."""
    with jax.named_scope("forward"):  # MJX's scope names, by which count_kernels.py splits an action
        for stage in (mjx.fwd_position, mjx.fwd_velocity, mjx.fwd_actuation, mjx.fwd_acceleration):
            data = stage(model, data)
        with jax.named_scope("solve"):
            return data.replace(qacc=exact_qacc(model, data))


RK4_OFFSETS = (0.0, 0.5, 0.5, 1.0)  # each stage's offset along the previous stage's slope
RK4_WEIGHTS = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


@jax.named_scope("exact_step")
def exact_step(model: mjx.Model, data: mjx.Data, unroll: bool = True) -> mjx.Data:
    """One RK4 step of ``model.opt.timestep``, MuJoCo's tableau, every stage through ``_forward``.

    The Reacher's joints are hinges, so positions integrate as plain sums of velocities. With
    ``unroll=False`` the four stages run as a loop: the same arithmetic (XLA may round the last bit
    of a few states otherwise), a quarter of the forward passes to compile, but no fusion across
    stages (1,232 operations an action against 862 on the CPU, results/PERFORMANCE.md).
    """
    dt, q0, v0 = model.opt.timestep, data.qpos, data.qvel
    offsets, weights = jnp.asarray(RK4_OFFSETS), jnp.asarray(RK4_WEIGHTS)

    def stage(i, carry):
        data, slope_q, slope_v, sum_q, sum_v = carry  # slope_*: the previous stage's (zero at the first)
        data = _forward(model, data.replace(qpos=q0 + offsets[i] * dt * slope_q, qvel=v0 + offsets[i] * dt * slope_v))
        return data, data.qvel, data.qacc, sum_q + weights[i] * data.qvel, sum_v + weights[i] * data.qacc

    zero = jnp.zeros_like(v0)
    last, _, _, sum_q, sum_v = jax.lax.fori_loop(0, len(RK4_OFFSETS), stage, (data, zero, zero, zero, zero),
                                                 unroll=unroll)
    return last.replace(qpos=q0 + dt * sum_q, qvel=v0 + dt * sum_v, time=data.time + dt)


SOLVERS = {"exact": exact_step, "mjx": mjx.step}


def step(state: State, action: jax.Array, model: mjx.Model | None = None, solver: str = "exact",
         unroll: int | bool = False, unroll_stages: bool | None = None) -> State:
    """Apply discrete action ``action`` (index into ACTIONS) for SUBSTEPS physics steps.

    ``model`` (default: ours, closed over as a constant), ``solver`` (a key of SOLVERS) and
    ``unroll`` (of the substeps' loop) let probes time the real step under other settings.
    ``unroll_stages``: the exact step's RK4 stages unrolled (fewer kernels an action: a GPU's
    cost, which is launches) or a loop (less to compile: a CPU's cost, whose programs spend
    longer compiling than running in tests and short runs); None: a loop on the CPU only.
    """
    model = mjx_model() if model is None else model
    if unroll_stages is None:
        unroll_stages = jax.default_backend() != "cpu"
    substep = functools.partial(exact_step, unroll=unroll_stages) if solver == "exact" else SOLVERS[solver]
    data = state.data.replace(ctrl=jnp.asarray(ACTIONS)[action])
    # a loop rather than an unrolled pair: half the code for XLA to compile
    data = jax.lax.fori_loop(0, SUBSTEPS, lambda _, d: substep(model, d), data, unroll=unroll)
    return State(data=data, obs=observe(data.qpos, data.qvel))


# The env value's step is jitted: traced inside a program it is one call whose jaxpr, and its
# batching under vmap, JAX caches, so the many programs and rollouts that step the Reacher trace
# MJX once per batching pattern, not once each (a rollout's trace: ~7 s -> 0.1 s on the CPU).
ENV = Env(reset=reset, step=jax.jit(step), num_actions=NUM_ACTIONS, obs_dim=OBS_DIM, episode_length=EPISODE_LENGTH,
          fingertip=fingertip_from_obs, joint_velocity=joint_velocity, link_lengths=LINK_LENGTHS)
