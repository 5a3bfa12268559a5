"""A two-hinge planar arm in closed form, every constant read from its MuJoCo model.

For an arm whose two hinges turn about the vertical axis, MuJoCo's forward dynamics reduce to a
2x2 mass matrix that depends on the elbow angle alone, its Coriolis and centrifugal terms, passive
damping and springs, the motors' gear, and at most one soft joint-limit row. ``from_model`` reads
those constants into an ``Arm`` (a pytree: a program may vmap over arm variants) and refuses any
model it cannot represent; ``step`` integrates them with MuJoCo's RK4 tableau. It lands where
``mjx.step`` solved to convergence lands (``tests/test_arm.py``), in a few hundred floating-point
operations instead of MJX's general pipeline.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

MINVAL = 1e-15  # MuJoCo's mjMINVAL
MINIMP, MAXIMP = 1e-4, 0.9999  # MuJoCo's clamp of solimp's impedances
RK4_OFFSETS = (0.0, 0.5, 0.5, 1.0)  # each stage's offset along the previous stage's slope (MuJoCo's RK4_A)
RK4_WEIGHTS = (1 / 6, 1 / 3, 1 / 3, 1 / 6)
# Options that change nothing here: the solver's warm start, and contacts (refused below anyway).
HARMLESS_FLAGS = mujoco.mjtDisableBit.mjDSBL_WARMSTART | mujoco.mjtDisableBit.mjDSBL_CONTACT


@struct.dataclass
class Arm:
    """The arm's constants, float32 arrays; joint 0 is the shoulder, joint 1 the elbow."""
    link_lengths: jax.Array  # (2,) shoulder to elbow, elbow to fingertip (m)
    shoulder_inertia: jax.Array  # link 1 about the shoulder, link 2's mass at the elbow (kg m^2)
    elbow_inertia: jax.Array  # link 2 about the elbow
    coupling: jax.Array  # (2,): M_12 = elbow_inertia + coupling . (cos q2, sin q2)
    armature: jax.Array  # (2,)
    damping: jax.Array  # (2,)
    stiffness: jax.Array  # (2,)
    spring_ref: jax.Array  # (2,)
    gear: jax.Array  # (2 joints, 2 actuators): the actuators' moment arms
    gain: jax.Array  # (2,) actuator force per unit control
    ctrl_range: jax.Array  # (2 actuators, 2); +-inf where unlimited
    force_range: jax.Array  # (2 actuators, 2); +-inf where unlimited
    limit_joint: jax.Array  # (2,) one-hot: the limited joint (zero: no limit)
    limit_range: jax.Array  # (2,)
    limit_margin: jax.Array
    limit_solimp: jax.Array  # (5,) clamped as MuJoCo clamps it
    limit_stiffness: jax.Array  # k and b of the reference acceleration, from solref
    limit_damping: jax.Array
    limit_invweight: jax.Array  # MuJoCo's diagonal approximation of the row's inverse mass
    timestep: jax.Array


def _refuse(problem: str) -> None:
    raise ValueError(f"the closed-form arm cannot represent this model: {problem}; step it with MJX "
                     f"(sfjax.envs.reacher.mjx_step)")


def check(model: mujoco.MjModel) -> None:
    """Refuse what the closed form leaves out, naming it."""
    hinge, joint_tr = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtTrn.mjTRN_JOINT
    if model.njnt != 2 or model.nv != 2 or np.any(model.jnt_type != hinge):
        _refuse(f"it has {model.njnt} joints of types {model.jnt_type.tolist()}, not two hinges")
    if not np.allclose(model.jnt_axis, [0, 0, 1]) or np.any(model.jnt_pos != 0):
        _refuse("a joint axis is not the body's z axis through its origin (the arm must be planar)")
    shoulder, elbow = model.jnt_bodyid
    if model.body_parentid[shoulder] != 0 or model.body_parentid[elbow] != shoulder:
        _refuse("the joints are not a shoulder on the world and an elbow on the shoulder's body")
    if not np.allclose(model.body_quat, [1, 0, 0, 0]):
        _refuse("a body is rotated against its parent")
    if not np.allclose(model.opt.gravity[:2], 0):
        _refuse("gravity has a component in the arm's plane")
    if model.opt.density or model.opt.viscosity:
        _refuse("fluid forces (opt density or viscosity)")
    if model.opt.disableflags & ~HARMLESS_FLAGS or model.opt.enableflags:
        _refuse(f"disabled or enabled physics flags ({model.opt.disableflags}, {model.opt.enableflags})")
    if model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        _refuse("its integrator is not RK4")
    if model.neq or model.ntendon or np.any(model.dof_frictionloss) or np.any(model.jnt_actfrclimited):
        _refuse("equality constraints, tendons, joint friction or joint actuator-force limits")
    pair = (model.geom_contype[:, None] & model.geom_conaffinity[None, :]) != 0
    other_body = model.geom_bodyid[:, None] != model.geom_bodyid[None, :]
    if not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT and np.any(pair & other_body):
        _refuse("geoms that can collide (contacts)")
    motor = ((model.actuator_trntype == joint_tr) & (model.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE)
             & (model.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED)
             & (model.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE))
    if model.nu != 2 or not motor.all():
        _refuse(f"its {model.nu} actuators are not two motors on joints")
    limited = np.flatnonzero(model.jnt_limited)
    if len(limited) > 1:
        _refuse("more than one joint limit (a second constraint row)")
    if len(limited) and np.diff(model.jnt_range[limited[0]])[0] <= 2 * model.jnt_margin[limited[0]]:
        _refuse("a joint range narrower than twice its margin (both of its limit rows active at once)")
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
    if tip < 0 or model.body_parentid[tip] != elbow:
        _refuse("no body named 'fingertip' on the elbow's body")
    for body in (elbow, tip):
        if model.body_pos[body][1] != 0 or model.body_pos[body][0] <= 0:
            _refuse("a link does not lie along its parent's x axis")


def from_model(model: mujoco.MjModel) -> Arm:
    """The closed form's constants of ``model``; ValueError naming what it cannot represent."""
    check(model)
    shoulder, elbow = model.jnt_bodyid
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
    link = lambda body: model.body_pos[body][:2]  # the offset of a body's origin in its parent's frame
    elbow_at = link(elbow)

    def link_inertia(joint_body: int) -> tuple[float, float, np.ndarray]:
        """(z inertia about the joint, mass, mass-weighted centre of mass in the joint's frame) of
        the bodies welded to ``joint_body`` (itself and its joint-less descendants)."""
        inertia, mass, moment = 0.0, 0.0, np.zeros(2)
        for body in range(1, model.nbody):
            origin, b = np.zeros(2), body
            while b != joint_body and b != 0 and model.body_jntnum[b] == 0:
                origin, b = origin + link(b), model.body_parentid[b]
            if b != joint_body:
                continue
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, model.body_iquat[body])
            izz = rot.reshape(3, 3)[2] ** 2 @ model.body_inertia[body]  # principal inertia rotated onto z
            com = origin + model.body_ipos[body][:2]
            m = model.body_mass[body]
            inertia, mass, moment = inertia + izz + m * com @ com, mass + m, moment + m * com
        return inertia, mass, moment

    i1, _, _ = link_inertia(shoulder)
    i2, m2, moment2 = link_inertia(elbow)
    # M_12 - i2 = sum over link 2 of m (elbow_at . R(q2) com): cos q2 (p . c) + sin q2 (p x c)
    coupling = np.array([elbow_at @ moment2, elbow_at[1] * moment2[0] - elbow_at[0] * moment2[1]])

    k = np.flatnonzero(model.jnt_limited)
    limit_joint, limit_range, margin = np.zeros(2), np.zeros(2), 0.0
    solimp, solref, invweight = np.array([0.9, 0.95, 0.001, 0.5, 2.0]), np.array([0.02, 1.0]), 1.0
    if len(k):
        k = k[0]
        limit_joint[k], limit_range, margin = 1.0, model.jnt_range[k], model.jnt_margin[k]
        solimp, solref = model.jnt_solimp[k].copy(), model.jnt_solref[k].copy()
        invweight = model.dof_invweight0[model.jnt_dofadr[k]]
    solimp[:2] = np.clip(solimp[:2], MINIMP, MAXIMP)
    solimp[2], solimp[3], solimp[4] = max(solimp[2], 0.0), np.clip(solimp[3], MINIMP, MAXIMP), max(solimp[4], 1.0)
    dmax = solimp[1]
    if solref[0] > 0:  # time constant (with MuJoCo's safety clamp) and damping ratio
        tc = max(solref[0], 2 * model.opt.timestep)
        stiff, damp = 1 / (dmax**2 * tc**2 * solref[1] ** 2), 2 / (dmax * tc)
    else:  # direct stiffness and damping
        stiff, damp = -solref[0] / dmax**2, -solref[1] / dmax

    def bounds(limited, lo_hi):
        return np.where(np.asarray(limited, bool)[:, None], lo_hi, [-np.inf, np.inf])

    gear = np.zeros((2, 2))
    gear[model.actuator_trnid[:, 0], np.arange(2)] = model.actuator_gear[:, 0]
    f32 = lambda x: jnp.asarray(np.asarray(x, np.float64), jnp.float32)
    return Arm(
        link_lengths=f32([np.linalg.norm(elbow_at), np.linalg.norm(link(tip))]),
        shoulder_inertia=f32(i1 + m2 * elbow_at @ elbow_at), elbow_inertia=f32(i2), coupling=f32(coupling),
        armature=f32(model.dof_armature), damping=f32(model.dof_damping), stiffness=f32(model.jnt_stiffness),
        spring_ref=f32(model.qpos_spring), gear=f32(gear), gain=f32(model.actuator_gainprm[:, 0]),
        ctrl_range=f32(bounds(model.actuator_ctrllimited, model.actuator_ctrlrange)),
        force_range=f32(bounds(model.actuator_forcelimited, model.actuator_forcerange)),
        limit_joint=f32(limit_joint), limit_range=f32(limit_range), limit_margin=f32(margin),
        limit_solimp=f32(solimp), limit_stiffness=f32(stiff), limit_damping=f32(damp),
        limit_invweight=f32(invweight), timestep=f32(model.opt.timestep))


def impedance(solimp: jax.Array, violation: jax.Array) -> jax.Array:
    """MuJoCo's impedance d(x) of a constraint ``violation`` (its position less its margin)."""
    dmin, dmax, width, mid, power = solimp
    x = jnp.clip(jnp.abs(violation) / jnp.maximum(width, MINVAL), 0.0, 1.0)
    below = x ** power / mid ** (power - 1)
    above = 1 - (1 - x) ** power / (1 - mid) ** (power - 1)
    imp = dmin + jnp.where(x <= mid, below, above) * (dmax - dmin)
    return jnp.where(width <= MINVAL, 0.5 * (dmin + dmax), imp)


def acceleration(arm: Arm, q: tuple, v: tuple, ctrl: tuple) -> tuple:
    """The joints' accelerations (rad/s^2) at positions ``q``, velocities ``v`` and controls ``ctrl``,
    each a (shoulder, elbow) pair, the joint limit's soft constraint included. Written on scalars:
    under vmap every operation is elementwise over the batch (2-vector products and stacks would
    each add kernels of their own)."""
    cos2, sin2 = jnp.cos(q[1]), jnp.sin(q[1])
    g = arm.coupling[0] * cos2 + arm.coupling[1] * sin2
    dg = arm.coupling[1] * cos2 - arm.coupling[0] * sin2  # dg / dq2
    m11 = arm.shoulder_inertia + arm.elbow_inertia + 2 * g + arm.armature[0]
    m12, m22 = arm.elbow_inertia + g, arm.elbow_inertia + arm.armature[1]
    bias = (dg * (2 * v[0] * v[1] + v[1] ** 2), -dg * v[0] ** 2)  # Coriolis and centrifugal
    actuator = [jnp.clip(arm.gain[i] * jnp.clip(ctrl[i], *arm.ctrl_range[i]), *arm.force_range[i]) for i in range(2)]
    force = [arm.gear[j, 0] * actuator[0] + arm.gear[j, 1] * actuator[1] - arm.damping[j] * v[j]
             - arm.stiffness[j] * (q[j] - arm.spring_ref[j]) - bias[j] for j in range(2)]
    inv_det = 1 / (m11 * m22 - m12**2)
    solve = lambda f0, f1: ((m22 * f0 - m12 * f1) * inv_det, (m11 * f1 - m12 * f0) * inv_det)  # M^-1 f
    smooth = solve(*force)

    # The limit row: MuJoCo minimises 0.5 (a - a0)' M (a - a0) + 0.5 D min(J a - aref, 0)^2, whose
    # minimiser is a0 + M^-1 J' f with f = D max(aref - J a0, 0) / (1 + D J M^-1 J').
    dot = lambda x: arm.limit_joint[0] * x[0] + arm.limit_joint[1] * x[1]
    qk = dot(q)
    lower, upper = qk - arm.limit_range[0], arm.limit_range[1] - qk  # each side's distance
    sign = jnp.where(lower < upper, 1.0, -1.0)  # J = sign * limit_joint
    violation = jnp.minimum(lower, upper) - arm.limit_margin
    imp = impedance(arm.limit_solimp, violation)
    aref = -arm.limit_damping * sign * dot(v) - arm.limit_stiffness * imp * violation
    inv_r = 1 / jnp.maximum(MINVAL, (1 - imp) / imp * arm.limit_invweight)
    minv_jt = tuple(sign * x for x in solve(*arm.limit_joint))
    f = inv_r * jnp.maximum(aref - sign * dot(smooth), 0.0) / (1 + inv_r * sign * dot(minv_jt))
    f = jnp.where(violation < 0, f, 0.0)  # MuJoCo makes the row only within the margin
    return tuple(a + m * f for a, m in zip(smooth, minv_jt))


def step(arm: Arm, q: jax.Array, v: jax.Array, ctrl: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One RK4 step of ``arm.timestep`` with MuJoCo's tableau: the new (positions, velocities).

    The four stages run as a loop: XLA fuses each consumer of a cheap elementwise value with its
    own copy of the value's computation, so four unrolled stages recompute one another many times
    over (7-9 ms against about 0.5 ms a step at 1000 envs on the 2-core CPU)."""
    dt, offsets, weights = arm.timestep, jnp.asarray(RK4_OFFSETS), jnp.asarray(RK4_WEIGHTS)
    q0, v0, ctrl = (q[0], q[1]), (v[0], v[1]), (ctrl[0], ctrl[1])
    axpy = lambda x, a, y: tuple(xi + a * yi for xi, yi in zip(x, y))  # x + a y, pairwise

    def stage(i, carry):
        slope_q, slope_v, sum_q, sum_v = carry  # the previous stage's slopes (zero before the first)
        qi, vi = axpy(q0, offsets[i] * dt, slope_q), axpy(v0, offsets[i] * dt, slope_v)
        ai = acceleration(arm, qi, vi, ctrl)
        return vi, ai, axpy(sum_q, weights[i], vi), axpy(sum_v, weights[i], ai)

    zero = (jnp.zeros_like(q0[0]), jnp.zeros_like(q0[0]))
    _, _, sum_q, sum_v = jax.lax.fori_loop(0, len(weights), stage, (zero, zero, zero, zero))
    return jnp.stack(axpy(q0, dt, sum_q)), jnp.stack(axpy(v0, dt, sum_v))
