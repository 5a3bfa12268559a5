"""Replay buffer as fixed-size arrays: pure init / add / sample, vmappable over seeds.

It stores next_obs beside obs, so a sampled transition never pairs the last state of one
episode with the first of the next.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    next_obs: jax.Array
    task: jax.Array  # index of the task whose reward was observed
    reward: jax.Array


@struct.dataclass
class Buffer:
    data: Transition  # each field has a leading axis of length capacity
    position: jax.Array  # next slot to write
    size: jax.Array  # filled slots

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(capacity: int, obs_dim: int) -> Buffer:
    if capacity <= 0:
        raise ValueError(f"buffer capacity must be positive, got {capacity}")
    data = Transition(
        obs=jnp.zeros((capacity, obs_dim)),
        action=jnp.zeros(capacity, jnp.int32),
        next_obs=jnp.zeros((capacity, obs_dim)),
        task=jnp.zeros(capacity, jnp.int32),
        reward=jnp.zeros(capacity),
    )
    return Buffer(data=data, position=jnp.array(0, jnp.int32), size=jnp.array(0, jnp.int32))


def add(buffer: Buffer, transition: Transition) -> Buffer:
    """Write one transition, overwriting the oldest once full."""
    data = jax.tree.map(lambda store, x: store.at[buffer.position].set(x), buffer.data, transition)
    return Buffer(
        data=data,
        position=(buffer.position + 1) % buffer.capacity,
        size=jnp.minimum(buffer.size + 1, buffer.capacity),
    )


def sample(buffer: Buffer, key: jax.Array, batch_size: int) -> Transition:
    """Uniform over filled slots (with replacement). Sampling an empty buffer gives slot 0."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda store: store[idx], buffer.data)
