"""A short real library phase, shared by the tests below (it compiles once: about a minute)."""

import dataclasses
import functools

import jax
import numpy as np
import pytest

from sfjax import config, tasks
from sfjax.config import AgentId
from sfjax.envs import reacher
from sfjax.loop import driver
from sfjax.loop import compiled
from sfjax.loop.phase import make_train
from sfjax.storage import stored

LIB = tasks.family("library", reacher.ENV)
# 8K steps, learning from 1K: enough for greedy returns to pull clear of the random agent
CFG = config.Config(steps=8_000, eval_every=1_000, learning_starts=1_000, target_period=500, buffer_size=8_000)
MARGIN = 3.0  # greedy return above the random agent's, per episode of T = 100 (measured: 5 to 8)
MAKE_PHASE = functools.partial(make_train, env=reacher.ENV, library=LIB, family=LIB, mask="own")


@pytest.fixture(scope="module")
def trained():
    return driver.train_groups(compiled.groups_by_config({AgentId("representation"): CFG}, MAKE_PHASE), 2,
                               progress=False).of_run()


def test_greedy_return_beats_random_agent(trained):
    m = trained.metrics[AgentId("representation")]
    final = m.eval_return[:, -2:].mean()  # last two evaluations, every seed and goal
    assert final > m.random_return.mean() + MARGIN
    assert m.eval_return.shape == (2, 8, 5) and m.episode_return.shape == (2, 80)


def test_seeds_differ(trained):
    w = trained.params[AgentId("representation")]["w"]
    assert not np.allclose(w[0], w[1])
    episodes = trained.metrics[AgentId("representation")].episode_return
    assert not np.allclose(episodes[0], episodes[1])


def test_every_task_is_trained(trained):
    counts = np.bincount(trained.metrics[AgentId("representation")].episode_task.ravel(), minlength=5)
    assert np.all(counts > 0)


def test_save_then_restore_gives_identical_arrays(trained, tmp_path):
    params = {a.name: p for a, p in trained.params.items()}
    stored.save(tmp_path / "library", stored.Library(params, {"representation": CFG}, 2, "library", LIB))
    restored = stored.load_library(tmp_path / "library", reacher.ENV)
    assert restored.agents == ["representation"] and restored.seeds == 2 and restored.family == "library"
    assert restored.configs == {"representation": CFG}
    jax.tree.map(np.testing.assert_array_equal, params, restored.params)
    np.testing.assert_array_equal(restored.tasks.goal, LIB.goal)


def test_missing_or_partial_library_is_named(tmp_path):
    with pytest.raises(stored.LibraryError, match="no skill library"):
        stored.load_library(tmp_path / "nothing", reacher.ENV)
    (tmp_path / "broken").mkdir()
    with pytest.raises(stored.LibraryError, match="partial or corrupt"):
        stored.load_library(tmp_path / "broken", reacher.ENV)


def test_seed_in_vmapped_batch_equals_seed_run_alone():
    # the fixture's program again (a compilation-cache hit), then a batch of one seed
    groups = compiled.groups_by_config({AgentId("representation"): dataclasses.replace(CFG, steps=CFG.eval_every)}, MAKE_PHASE)
    keys = driver.train_keys(2, 1)
    _, ((batched,),), _ = driver.run_phase(groups, [keys], progress=False)
    _, ((alone,),), _ = driver.run_phase(groups, [keys[:, 1:2]], progress=False)
    np.testing.assert_allclose(alone.episode_return[0], batched.episode_return[1], rtol=1e-5)
    np.testing.assert_allclose(alone.losses[0], batched.losses[1], rtol=1e-4, atol=1e-6)
    assert not np.allclose(batched.episode_return[0], batched.episode_return[1])


def test_no_prng_key_is_reused():
    groups = compiled.groups_by_config({AgentId("representation"): dataclasses.replace(CFG, steps=CFG.eval_every)}, MAKE_PHASE)
    with jax.debug_key_reuse(True):
        with pytest.raises(jax.errors.KeyReuseError):  # the checker is on: a reused key is caught
            jax.jit(lambda k: jax.random.uniform(k) + jax.random.uniform(k))(jax.random.key(0))
        driver.run_phase(groups, [driver.train_keys(2, 1)], progress=False)
