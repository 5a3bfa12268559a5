"""The physics check: one action of the closed-form arm against gymnasium's Reacher-v5 stepped by
native MuJoCo with its default solver (100 iterations), from random states and from states driven
against the elbow limit at full torque."""

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sfjax.envs import reacher

N = 200  # states of each kind


def limit_states(rng, n):
    """The elbow within 0.1 rad of a limit, moving towards it, pushed into it at full torque."""
    side = rng.choice([-1.0, 1.0], n)
    qpos = np.stack([rng.uniform(-np.pi, np.pi, n), side * rng.uniform(2.9, reacher.ELBOW_LIMIT, n)], -1)
    qvel = np.stack([rng.uniform(-20, 20, n), side * rng.uniform(0, 20, n)], -1)
    into = {1.0: [2, 3, 4], -1.0: [6, 7, 8]}  # actions whose elbow torque is +1 or -1
    actions = np.array([rng.choice(into[s]) for s in side])
    return qpos, qvel, actions


def random_states(rng, n):
    qpos = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-reacher.ELBOW_LIMIT, reacher.ELBOW_LIMIT, n)], -1)
    return qpos, rng.uniform(-20, 20, (n, 2)), rng.integers(0, reacher.NUM_ACTIONS, n)


def gymnasium_step(env, qpos, qvel, action):
    """Reacher-v5's own step (2 frames of native MuJoCo, its default solver) from (qpos, qvel),
    the target left where reset put it: (fingertip xy, joint velocities)."""
    target = env.unwrapped.data.qpos[2:].copy()
    env.unwrapped.set_state(np.concatenate([qpos, target]), np.concatenate([qvel, [0.0, 0.0]]))
    env.step(reacher.ACTIONS[action])
    mujoco.mj_kinematics(env.unwrapped.model, env.unwrapped.data)  # mj_step leaves xpos at the last substep's start
    return env.unwrapped.get_body_com("fingertip")[:2].copy(), env.unwrapped.data.qvel[:2].copy()


@pytest.fixture(scope="module")
def gym_env():
    env = gymnasium.make("Reacher-v5")
    env.reset(seed=0)
    assert env.unwrapped.frame_skip == reacher.SUBSTEPS and env.unwrapped.model.opt.iterations == 100
    yield env
    env.close()


@pytest.mark.parametrize("kind", [random_states, limit_states])
def test_one_action_lands_where_gymnasium_reacher_v5_lands(kind, gym_env):
    qpos, qvel, actions = kind(np.random.default_rng(0), N)
    start = jax.vmap(reacher.make_state)(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))
    ours = jax.jit(jax.vmap(reacher.step))(start, jnp.asarray(actions))
    tips, vels = zip(*(gymnasium_step(gym_env, qpos[i], qvel[i], actions[i]) for i in range(N)))
    tip_error = np.linalg.norm(np.asarray(reacher.fingertip_from_obs(ours.obs)) - np.stack(tips), axis=-1)
    vel_error = np.abs(np.asarray(ours.qvel) - np.stack(vels))
    # float32 round-off of gymnasium's float64 solve (the MJX-forward step this replaced: 1.005e-7 m and
    # 2.3e-6 rad/s on the random states, 6.1e-8 m and 4.1e-6 rad/s on the limit states)
    assert tip_error.max() < 1.1e-7 and vel_error.max() < 5e-6, (tip_error.max(), vel_error.max())
    if kind is limit_states:  # the limit was met: the elbow velocity changed by the constraint
        assert np.mean(np.abs(np.stack(vels)[:, 1]) < np.abs(qvel[:, 1])) > 0.5
