"""Episodes from reset under a policy: the one rollout loop, shared by evaluation, transfer's
reward-prediction samples, the figures and the bench.

A policy is ``policy(obs, key) -> action``; ``Agent.gpi_action`` with its parameters bound is
one. The rollout carries its key and splits it every step (keys passed as scan inputs under
vmap read as reuse to ``jax.debug_key_reuse``).
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp

from sfjax.buffer import Transition
from sfjax.envs.base import Env

Policy = Callable[[jax.Array, jax.Array], jax.Array]


def step_transition(obs, action, next_obs):
    return obs, action, next_obs


def rollout(env: Env, key: jax.Array, policy: Policy, steps: int, record: Callable = step_transition):
    """One episode of ``steps`` actions from env.reset. Each step keeps record(obs, action,
    next_obs), stacked on a leading axis of ``steps`` (default: the three arrays). A reward
    recorded inside the loop is bit-identical to the training loop's; one computed afterwards,
    vectorised over steps, may differ in the last bit."""
    k_reset, k_steps = jax.random.split(key)

    def body(carry, _):
        state, key = carry
        key, k_act = jax.random.split(key)
        action = policy(state.obs, k_act)
        nxt = env.step(state, action)
        return (nxt, key), record(state.obs, action, nxt.obs)

    return jax.lax.scan(body, (env.reset(k_reset), k_steps), None, steps)[1]


def random_policy(env: Env) -> Policy:
    return lambda obs, key: jax.random.randint(key, (), 0, env.num_actions)


def transitions(env: Env, key: jax.Array, policy: Policy, episodes: int) -> Transition:
    """``episodes`` full episodes as transitions with leaves (episodes * T, ...); task and reward
    are left at zero for the caller's tasks."""
    obs, actions, next_obs = jax.vmap(lambda k: rollout(env, k, policy, env.episode_length))(
        jax.random.split(key, episodes))
    n = episodes * env.episode_length
    zeros = jnp.zeros(n, jnp.int32)
    return Transition(obs.reshape(n, -1), actions.reshape(n), next_obs.reshape(n, -1), zeros, zeros * 0.0)


@functools.partial(jax.jit, static_argnums=(0, 2))
def random_transitions(env: Env, key: jax.Array, episodes: int) -> Transition:
    """Transitions of a uniformly random policy: leaves of shape (episodes * T, ...)."""
    return transitions(env, key, random_policy(env), episodes)
