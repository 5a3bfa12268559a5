"""Discrete-action MuJoCo Reacher as pure functions.

The model is gymnasium's Reacher-v5 arm (``reacher.xml`` beside this file) without the target:
two links (0.1 m and 0.11 m to the fingertip), gear 200, damping 1, armature 1, RK4 at
dt = 0.01, two physics substeps per action, elbow limited to +-3 rad.

``step`` runs the arm's closed form (``sfjax.envs.arm``), every constant read from the model:
the elbow limit, the model's only constraint, is one row of MuJoCo's soft-constraint model solved
exactly, so it lands where native MuJoCo's default solver lands (``tests/test_physics.py``) in a
few hundred floating-point operations an action. ``mjx_step`` steps any model with ``mjx.step``
and the model's solver options (one Newton iteration, four line searches in ``reacher.xml``): the
general path, the reference the tests and probes compare against. Euler would be cheaper still
but moves the fingertip by centimetres per action, so we keep RK4.
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from sfjax.envs import arm as arm_lib
from sfjax.envs import arm_models
from sfjax.envs.base import Env

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints "Failed to import warp" without its optional GPU backend
    from mujoco import mjx

XML_PATH = pathlib.Path(__file__).with_name("reacher.xml")
SUBSTEPS = 2
EPISODE_LENGTH = 100  # actions per episode; episodes never terminate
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
    qpos: jax.Array  # joint angles (rad): shoulder, elbow
    qvel: jax.Array  # joint velocities (rad/s)
    obs: jax.Array  # [theta1 wrapped to [-pi, pi), theta2, dtheta1 / 10, dtheta2 / 10]
    arm: arm_lib.Arm | None = None  # an arm given or drawn at reset; None: the env's own, folded in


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


def fingertip_from_obs(obs: jax.Array, link_lengths: tuple[float, float] | None = None) -> jax.Array:
    """Fingertip (x, y) in metres from the joint angles of an observation (forward kinematics)."""
    l1, l2 = link_lengths or LINK_LENGTHS
    t1, t12 = obs[..., 0], obs[..., 0] + obs[..., 1]
    return jnp.stack([l1 * jnp.cos(t1) + l2 * jnp.cos(t12), l1 * jnp.sin(t1) + l2 * jnp.sin(t12)], -1)


def make_state(qpos: jax.Array, qvel: jax.Array) -> State:
    """A State at the given joint positions (rad) and velocities (rad/s)."""
    qpos, qvel = jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)
    return State(qpos=qpos, qvel=qvel, obs=observe(qpos, qvel))


def reset(key: jax.Array, arm: arm_lib.Arm | None = None, *, elbow: float = jnp.pi / 2) -> State:
    """theta1 ~ U(-pi, pi), theta2 ~ U(-elbow, elbow) (pi/2, or the elbow's limit where narrower),
    zero velocity; the state steps in ``arm`` where given (one of the env's shape: ``Env.edit``)."""
    k1, k2 = jax.random.split(key)
    qpos = jnp.stack(
        [jax.random.uniform(k1, (), minval=-jnp.pi, maxval=jnp.pi),
         jax.random.uniform(k2, (), minval=-elbow, maxval=elbow)]
    )
    return make_state(qpos, jnp.zeros(2)).replace(arm=arm)


def joint_velocity(obs: jax.Array) -> jax.Array:
    """dtheta / 10 of both joints, as observed."""
    return obs[..., 2:4]


def step(state: State, action: jax.Array, arm: arm_lib.Arm | None = None) -> State:
    """Apply discrete action ``action`` (index into ACTIONS) for SUBSTEPS steps of the closed-form
    arm (default: the bundled arm's constants, folded into the program)."""
    arm = state.arm if state.arm is not None else ARM if arm is None else arm
    qpos, qvel, ctrl = state.qpos, state.qvel, jnp.asarray(ACTIONS)[action]
    for _ in range(SUBSTEPS):
        qpos, qvel = arm_lib.step(arm, qpos, qvel, ctrl)
    return State(qpos=qpos, qvel=qvel, obs=observe(qpos, qvel), arm=state.arm)


def random_reset(key: jax.Array, arms: arm_lib.Arm, elbow: float = jnp.pi / 2) -> State:
    """``reset`` in an arm drawn uniformly from ``arms`` (leading axis: the arms), which the state
    carries: domain randomisation, one arm an episode."""
    k_arm, k_state = jax.random.split(key)
    i = jax.random.randint(k_arm, (), 0, jax.tree.leaves(arms)[0].shape[0])
    return reset(k_state, jax.tree.map(lambda x: x[i], arms), elbow=elbow)


def mjx_step(state: State, action: jax.Array, model: mjx.Model | None = None) -> State:
    """``step`` through MJX's general pipeline (``mjx.step``, the model's solver options), for any
    model of the arm's two joints and two actuators: the reference the closed form is checked and
    timed against."""
    model = mjx_model() if model is None else model
    data = mjx.make_data(model).replace(qpos=state.qpos, qvel=state.qvel, ctrl=jnp.asarray(ACTIONS)[action])
    data = jax.lax.fori_loop(0, SUBSTEPS, lambda _, d: mjx.step(model, d), data)
    return State(qpos=data.qpos, qvel=data.qvel, obs=observe(data.qpos, data.qvel))


# Goal coordinates (the paper shows its goals only in its Figure 3): the library goals sit on a
# ring of radius 0.15 m, 72 degrees apart, so that together they cover the whole workspace (reach
# 0.21 m); the 8 transfer goals sit closer to the centre (the paper's footnote) on a ring of radius
# 0.1 m, rotated by 22.5 degrees so that none coincides with a library direction. Both rings lie
# well inside the reachable annulus [0.018, 0.21] m; another arm's rings keep their place in its
# annulus.
GOAL_RINGS = (("library", 0.15, 5, 90.0), ("goal", 0.10, 8, 22.5))
STATE_NAMES = ("theta1", "theta2", "dtheta1 / 10", "dtheta2 / 10")
STATE_RANGES = ((-math.pi, math.pi), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0))  # angles wrapped; velocities / 10
BUNDLED = "reacher.xml"


def reach_of(arm: arm_lib.Arm) -> tuple[float, float]:
    """The fingertip's nearest and farthest distances from the shoulder (the elbow bent to its
    limit, or folded back where it has none, and straight)."""
    l1, l2 = (float(x) for x in arm.link_lengths)
    bend = float(arm.limit_range[1]) if float(arm.limit_joint[1]) else math.pi
    return math.sqrt(max(l1**2 + l2**2 + 2 * (l1 * l2) * math.cos(bend), 0.0)), l1 + l2


@functools.cache
def _env(source: str, xml: str, edits: tuple, random: tuple = ()) -> Env:
    arm = arm_lib.from_model(arm_models.compiled(xml, dict(edits), source))
    arms = [arm_lib.from_model(arm_models.compiled(xml, {**dict(edits), **combo}, source))
            for combo in arm_models.combinations(dict(random))]
    lengths, reach = tuple(float(x) for x in arm.link_lengths), reach_of(arm)
    rings = GOAL_RINGS
    if source != BUNDLED or edits:  # each ring where it lies in the bundled arm's annulus
        (lo0, hi0), (lo, hi) = DEFAULT_REACH, reach
        rings = tuple((n, lo + (r - lo0) * (hi - lo) / (hi0 - lo0), k, a) for n, r, k, a in GOAL_RINGS)
    limit = float(arm.limit_range[1]) if float(arm.limit_joint[1]) else math.inf
    stem = [] if source == BUNDLED else ["model-" + pathlib.Path(source).stem]
    elbow = min(jnp.pi / 2, limit)
    reset_ = functools.partial(reset, elbow=elbow)
    if arms:
        reset_ = functools.partial(random_reset, arms=jax.tree.map(lambda *x: jnp.stack(x), *arms), elbow=elbow)
    name = stem + [f"{k}{v:g}" for k, v in edits] + (["random"] + [f"{k}{','.join(f'{v:g}' for v in vs)}"
                                                                    for k, vs in random] if random else [])
    return Env(reset=reset_, step=functools.partial(step, arm=arm),
               num_actions=NUM_ACTIONS, obs_dim=OBS_DIM, episode_length=EPISODE_LENGTH,
               fingertip=functools.partial(fingertip_from_obs, link_lengths=lengths), joint_velocity=joint_velocity,
               link_lengths=lengths, reach=reach, actions=tuple(tuple(float(c) for c in a) for a in ACTIONS),
               goal_rings=rings, state_names=STATE_NAMES, state_ranges=STATE_RANGES,
               name="-".join(name), arm=arm_models.record(source, xml, dict(edits), arm, dict(random)), dynamics=None if arms else arm,
               edit=lambda **more: _env(source, xml, tuple(arm_models.check_edits({**dict(edits), **more}).items()), random))


def make_env(model: str | pathlib.Path | None = None, random: dict | None = None, **edits: float) -> Env:
    """The Reacher on the arm of ``model`` (an MJCF file of a two-hinge planar arm; None: the
    bundled reacher.xml) with ``edits`` (``arm_models.EDITS``, say gear=100) applied; ``random``
    ({field: [values]}): each episode's arm drawn from every combination of these values, over
    the edits. ValueError in one line for a model the closed form cannot represent or a value
    out of range. Equal arguments give the same Env, so compiled programs are shared."""
    source, xml = BUNDLED, XML_PATH.read_text()
    if model is not None:
        source = str(model)
        try:
            xml = pathlib.Path(model).read_text()
        except (OSError, UnicodeDecodeError) as err:
            raise ValueError(f"cannot read the arm model {model}: {err}") from None
    return _env(source, xml, tuple(arm_models.check_edits(edits).items()), arm_models.check_random(random or {}))


def env_of(record: dict) -> Env:
    """The Env of an arm a run recorded (``Env.arm``)."""
    return _env(record["model"], record["xml"], tuple(arm_models.check_edits(record["edits"]).items()),
                arm_models.check_random(record.get("random", {})))


ENV = make_env()
ARM = arm_lib.from_model(mj_model())  # the bundled arm's closed-form constants
LINK_LENGTHS = ENV.link_lengths  # shoulder to elbow, elbow to fingertip (m)
REACH_MIN, REACH = DEFAULT_REACH = ENV.reach
ELBOW_LIMIT = float(ARM.limit_range[1])
