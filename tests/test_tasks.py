import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax import tasks
from sfjax.api import task_inputs
from sfjax.envs import reacher

ENV = reacher.ENV


def obs_at(theta1, theta2, v1=0.0, v2=0.0):
    return jnp.array([theta1, theta2, v1 / 10, v2 / 10])


def test_goal_reward_by_hand():
    # straight arm along +x puts the fingertip at (0.21, 0)
    task = tasks.goal_task(0.1, 0.1)
    expected = 1 - math.hypot(0.21 - 0.1, 0.0 - 0.1)
    assert float(tasks.reward(task, obs_at(0.0, 0.0), ENV)) == pytest.approx(expected, abs=1e-6)
    # elbow at 90 degrees: tip at (0.1, 0.11)
    assert float(tasks.reward(task, obs_at(0.0, math.pi / 2), ENV)) == pytest.approx(1 - 0.01, abs=1e-6)


def test_speed_reward_by_hand():
    task = tasks.speed_task(1, -1)
    assert float(tasks.reward(task, obs_at(0.3, 0.1, v1=12.0, v2=4.0), ENV)) == pytest.approx(1.2 - 0.4, abs=1e-6)


def test_weighted_sum():
    a, b = tasks.goal_task(0.1, 0.0), tasks.speed_task(0, 1)
    mix = tasks.weighted_sum([(0.5, a), (2.0, b)])
    obs = obs_at(0.4, -0.7, v1=3.0, v2=-5.0)
    expected = 0.5 * tasks.reward(a, obs, ENV) + 2.0 * tasks.reward(b, obs, ENV)
    assert float(tasks.reward(mix, obs, ENV)) == pytest.approx(float(expected), abs=1e-6)


def test_family_sizes_and_reach():
    sizes = {"library": 5, "goal": 8, "speed": 8}
    for name, n in sizes.items():
        fam = tasks.family(name, reacher.ENV)
        assert tasks.num_tasks(fam) == n
    for name in ("library", "goal"):
        goals = np.asarray(tasks.family(name, reacher.ENV).goal[:, 0])
        radii = np.linalg.norm(goals, axis=-1)
        assert np.all(radii <= reacher.REACH) and np.all(radii >= reacher.REACH_MIN)
    lib_r = np.linalg.norm(np.asarray(tasks.family("library", reacher.ENV).goal[:, 0]), axis=-1)
    goal_r = np.linalg.norm(np.asarray(tasks.family("goal", reacher.ENV).goal[:, 0]), axis=-1)
    assert goal_r.max() < lib_r.min()  # transfer goals are closer to the centre
    speeds = {tuple(m) for m in np.asarray(tasks.family("speed", reacher.ENV).speed).tolist()}
    assert len(speeds) == 8 and (0.0, 0.0) not in speeds


def test_every_goal_is_reached_by_some_arm_pose():
    grid = np.linspace(-np.pi, np.pi, 241)
    t1, t2 = np.meshgrid(grid, np.clip(grid, -3, 3))
    obs = np.stack([t1.ravel(), t2.ravel(), 0 * t1.ravel(), 0 * t1.ravel()], -1)
    tips = np.asarray(reacher.fingertip_from_obs(obs))
    for name in ("library", "goal"):
        for g in np.asarray(tasks.family(name, reacher.ENV).goal[:, 0]):
            assert np.min(np.linalg.norm(tips - g, axis=-1)) < 5e-3


def test_family_rewards_vmap():
    fam = tasks.family("library", reacher.ENV)
    obs = obs_at(0.2, 0.4)
    r = jax.jit(tasks.rewards, static_argnums=2)(fam, obs, ENV)
    assert r.shape == (5,)
    for j in range(5):
        single = tasks.reward(jax.tree.map(lambda x: x[j], fam), obs, ENV)
        assert float(r[j]) == pytest.approx(float(single), abs=1e-6)


def test_stack_pads_goal_terms():
    fam = tasks.stack([tasks.goal_task(0.1, 0.0), tasks.speed_task(1, 0),
                       tasks.weighted_sum([(1.0, tasks.goal_task(0, 0.1)), (1.0, tasks.goal_task(0, -0.1))])])
    assert fam.goal_weight.shape == (3, 2) and fam.goal.shape == (3, 2, 2)
    obs = obs_at(1.0, 0.5, v1=7.0)
    assert float(tasks.rewards(fam, obs, ENV)[1]) == pytest.approx(0.7, abs=1e-6)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: tasks.family("speeds", reacher.ENV), "unknown task family"),
        (lambda: task_inputs.check_reach(tasks.goal_task(0.3, 0.0), ENV), "out of reach"),
        (lambda: task_inputs.check_reach(tasks.goal_task(0.0, 0.0), ENV), "out of reach"),
        (lambda: tasks.goal_task(float("nan"), 0.1), "finite"),
        (lambda: tasks.speed_task(1.0, float("inf")), "finite"),
        (lambda: tasks.weighted_sum([]), "at least one"),
    ],
)
def test_bad_input_names_the_problem(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize("name", ["library", "goal", "speed"])
def test_task_json_round_trip_keeps_every_shape(name):
    """A family stored in a checkpoint's JSON comes back with its shapes, also the speed family,
    whose goal terms are empty ((8, 0, 2) would come back (8, 0) from the bare list)."""
    fam = tasks.family(name, reacher.ENV)
    back = tasks.from_json(json.loads(json.dumps(tasks.to_json(fam))))
    for a, b in zip(jax.tree.leaves(fam), jax.tree.leaves(back)):
        assert np.shape(a) == np.shape(b)
        np.testing.assert_array_equal(a, b)


def test_added_goal_terms_of_zero_weight_keep_every_reward_to_float32_rounding():
    obs = jax.random.uniform(jax.random.key(0), (256, 4), minval=-3.0, maxval=3.0)
    for name in ("goal", "speed", "library"):
        family = tasks.family(name, reacher.ENV)
        padded = tasks.with_goal_terms(family, family.num_goal_terms + 2)
        assert padded.num_goal_terms == family.num_goal_terms + 2
        rewards = lambda f: np.asarray(jax.vmap(lambda o: tasks.rewards(f, o, ENV))(obs))
        np.testing.assert_allclose(rewards(padded), rewards(family), rtol=3e-7, atol=1e-7)  # a few ulps
    with pytest.raises(ValueError, match="goal terms"):
        tasks.with_goal_terms(tasks.family("goal", reacher.ENV), 0)


def test_the_reach_check_passes_the_families_and_the_padding_of_zero_weight():
    """Padded goal terms sit at the base, out of reach, with weight 0: they reward nothing."""
    for name in tasks.families(reacher.ENV):
        task_inputs.check_reach(tasks.with_goal_terms(tasks.family(name, reacher.ENV), 2), ENV)


def test_a_goal_family_is_the_envs_ring():
    """The goal families are the env's facts (``Env.goal_rings``): another env names other rings,
    whose goals lie where its rings say; a name it does not know is refused naming its own."""
    import dataclasses

    env = dataclasses.replace(reacher.ENV, goal_rings=(("near", 0.05, 3, 0.0),))
    assert tasks.families(env) == ("near", "speed") and tasks.families(reacher.ENV) == ("library", "goal", "speed")
    goals = np.asarray(tasks.family("near", env).goal)[:, 0]
    np.testing.assert_allclose(np.linalg.norm(goals, axis=-1), 0.05, rtol=1e-6)
    np.testing.assert_allclose(goals[0], [0.05, 0.0], atol=1e-7)
    with pytest.raises(ValueError, match="unknown task family 'library'; choose one of near, speed"):
        tasks.family("library", env)
