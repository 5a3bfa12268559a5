import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax.learning import buffer


def transition(i):
    return buffer.Transition(
        obs=jnp.full(4, float(i)), action=jnp.array(i % 9), next_obs=jnp.full(4, i + 0.5),
        task=jnp.array(i % 5), reward=jnp.array(float(i)),
    )


def fill(buf, values):
    for i in values:
        buf = buffer.add(buf, transition(i))
    return buf


def test_shapes_and_size():
    buf = fill(buffer.init(8, 4), range(3))
    assert int(buf.size) == 3 and int(buf.position) == 3
    batch = buffer.sample(buf, jax.random.PRNGKey(0), 16)
    assert batch.obs.shape == (16, 4) and batch.next_obs.shape == (16, 4)
    assert batch.action.shape == (16,) and batch.action.dtype == jnp.int32


def test_sampling_only_from_filled_slots():
    buf = fill(buffer.init(100, 4), range(5))
    batch = buffer.sample(buf, jax.random.PRNGKey(1), 1000)
    assert set(np.asarray(batch.reward).tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0}
    np.testing.assert_allclose(batch.next_obs[:, 0], batch.reward + 0.5)  # rows stay together


def test_wrap_around_overwrites_oldest():
    buf = fill(buffer.init(4, 4), range(6))
    assert int(buf.size) == 4 and int(buf.position) == 2
    np.testing.assert_array_equal(buf.data.reward, [4.0, 5.0, 2.0, 3.0])


def test_vmapped_over_seeds():
    bufs = jax.vmap(lambda _: buffer.init(6, 4))(jnp.arange(3))
    add = jax.jit(jax.vmap(buffer.add))
    for i in range(4):
        bufs = add(bufs, jax.vmap(lambda s: transition(i).replace(reward=jnp.float32(10 * s + i)))(jnp.arange(3)))
    np.testing.assert_array_equal(bufs.size, [4, 4, 4])
    batch = jax.vmap(buffer.sample, (0, 0, None))(bufs, jax.random.split(jax.random.PRNGKey(2), 3), 50)
    assert batch.reward.shape == (3, 50)
    for s in range(3):
        assert set(np.asarray(batch.reward[s]).tolist()) <= {10.0 * s + i for i in range(4)}


def test_bad_capacity():
    with pytest.raises(ValueError, match="capacity"):
        buffer.init(0, 4)
