import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from sfjax.envs import reacher

N_STATES = 64


def random_states(seed, n=N_STATES, max_speed=20.0):
    rng = np.random.default_rng(seed)
    qpos = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n)], -1)
    qvel = rng.uniform(-max_speed, max_speed, (n, 2))
    actions = rng.integers(0, reacher.NUM_ACTIONS, n)
    return qpos, qvel, actions


def native_step(model, qpos, qvel, action):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    data.ctrl[:] = reacher.ACTIONS[action]
    mujoco.mj_step(model, data, reacher.SUBSTEPS)
    return data.qpos.copy(), data.qvel.copy()


# compiled once for the whole file
STEP = jax.jit(reacher.step)
VSTEP = jax.jit(jax.vmap(reacher.step))


def default_solver_model():
    return reacher.native_model(iterations=100, ls_iterations=50)  # MuJoCo's defaults


def test_cheap_solver_lands_where_default_solver_lands():
    """One action from the same state: our solver settings against Reacher-v5's defaults."""
    ours, default = reacher.mj_model(), default_solver_model()
    qpos, qvel, actions = random_states(1)
    for i in range(N_STATES):
        q1, v1 = native_step(ours, qpos[i], qvel[i], actions[i])
        q2, v2 = native_step(default, qpos[i], qvel[i], actions[i])
        tip1, tip2 = (np.asarray(reacher.fingertip_from_obs(np.concatenate([q, [0, 0]]))) for q in (q1, q2))
        assert np.linalg.norm(tip1 - tip2) < 1e-5
        np.testing.assert_allclose(v1, v2, atol=1e-2)


def test_model_is_the_reacher_arm():
    m = reacher.mj_model()
    assert m.nq == 2 and m.nu == 2
    np.testing.assert_allclose(m.actuator_gear[:, 0], 200.0)
    np.testing.assert_allclose(m.dof_damping, 1.0)
    np.testing.assert_allclose(m.dof_armature, 1.0)
    np.testing.assert_allclose(m.jnt_range[1], [-3.0, 3.0])
    assert m.opt.timestep == 0.01 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_fingertip_matches_mujoco_kinematics():
    m = reacher.mj_model()
    d = mujoco.MjData(m)
    tip_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
    qpos, qvel, _ = random_states(2, n=8)
    for q, v in zip(qpos, qvel):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        state = reacher.make_state(q, v)
        np.testing.assert_allclose(reacher.fingertip_from_obs(state.obs), d.xpos[tip_id, :2], atol=1e-6)


def test_action_table():
    assert reacher.ACTIONS.shape == (9, 2)
    assert len({tuple(a) for a in reacher.ACTIONS}) == 9
    np.testing.assert_array_equal(reacher.ACTIONS[2], [1, 1])
    np.testing.assert_array_equal(reacher.ACTIONS[6], [-1, -1])


def test_reset_and_step_under_jit_and_vmap():
    keys = jax.random.split(jax.random.PRNGKey(0), N_STATES)
    states = jax.jit(jax.vmap(reacher.reset))(keys)
    obs = np.asarray(states.obs)
    assert obs.shape == (N_STATES, reacher.OBS_DIM)
    assert np.all(np.abs(obs[:, 0]) <= np.pi) and np.all(np.abs(obs[:, 1]) <= np.pi / 2)
    np.testing.assert_array_equal(obs[:, 2:], 0.0)
    assert len(np.unique(obs[:, 0])) == N_STATES  # keys differ, so do states

    acts = jax.random.randint(jax.random.PRNGKey(1), (30, N_STATES), 0, reacher.NUM_ACTIONS)
    single = jax.tree.map(lambda x: x[3], states)
    traj = []
    for a in acts:
        states = VSTEP(states, a)
        single = STEP(single, a[3])
        traj.append(np.asarray(states.obs))
    traj = np.stack(traj)
    assert np.all(traj[..., 0] >= -np.pi) and np.all(traj[..., 0] < np.pi)
    assert np.all(np.abs(traj[..., 1]) <= reacher.ELBOW_LIMIT + 0.3)  # the limit is soft
    assert np.all(np.isfinite(traj))
    np.testing.assert_allclose(single.obs, states.obs[3], atol=1e-4)


def test_theta1_is_wrapped():
    state = reacher.make_state(jnp.array([3 * np.pi + 0.5, 0.2]), jnp.array([10.0, -20.0]))
    np.testing.assert_allclose(state.obs, [-np.pi + 0.5, 0.2, 1.0, -2.0], atol=1e-5)


def test_full_speed_spin_wraps_theta1():
    state = reacher.make_state(jnp.zeros(2), jnp.zeros(2))
    for _ in range(60):
        state = STEP(state, jnp.int32(1))  # full positive shoulder torque
    assert abs(float(state.qpos[0])) > np.pi  # the arm went past half a turn
    assert -np.pi <= float(state.obs[0]) < np.pi


def test_elbow_limit_holds_under_full_torque():
    state = reacher.make_state(jnp.zeros(2), jnp.zeros(2))
    elbow = []
    for _ in range(60):
        state = STEP(state, jnp.int32(3))  # full positive elbow torque
        elbow.append(float(state.obs[1]))
    # native MuJoCo overshoots the soft limit to 3.24 rad on this trajectory
    assert 3.0 < max(elbow) < 3.3
