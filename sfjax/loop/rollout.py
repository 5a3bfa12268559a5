"""Episodes from reset under a policy: ``rollout``, one episode (the figures, the GIF, the
bench), and ``lockstep``, many batches of episodes with one batched env step per action (training's
evaluation, a transfer's measurements), each episode key for key the one ``rollout`` runs.

A policy is ``policy(obs, key) -> action``; ``Agent.gpi_action`` with its parameters bound is
one. The rollout carries its key and splits it every step (keys passed as scan inputs under
vmap read as reuse to ``jax.debug_key_reuse``).
"""

from __future__ import annotations

import functools
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from sfjax.envs.base import Env, reset
from sfjax.learning.agent import Policy
from sfjax.learning.buffer import Transition
from sfjax.loop.compile_time import RUN_ONCE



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


def step_batched(env: Env, envs: Sequence, actions: Sequence[jax.Array]) -> list:
    """One batched env step for several batches of envs: batch i's leaves and actions[i] have
    the same leading axes, any shape. Returns the next envs, batch by batch."""
    leads = [a.shape for a in actions]
    flat = lambda x, lead: x.reshape(int(np.prod(lead)), *x.shape[len(lead):])  # leaves may be empty
    stacked = jax.tree.map(lambda *xs: jnp.concatenate([flat(x, l) for x, l in zip(xs, leads)]), *envs)
    nxt = jax.vmap(env.step)(stacked, jnp.concatenate([a.reshape(-1) for a in actions]))
    bounds = np.cumsum([0] + [int(np.prod(l)) for l in leads])
    return [jax.tree.map(lambda x: x[lo:hi].reshape(*l, *x.shape[1:]), nxt) for l, lo, hi in zip(leads, bounds, bounds[1:])]


def _split(keys: jax.Array) -> tuple[jax.Array, jax.Array]:
    # unpacked per key: the key-reuse checker reads two slices of one moved split array as a reuse
    two = jax.vmap(lambda key: tuple(jax.random.split(key)))(keys.reshape(-1))
    return tuple(x.reshape(keys.shape) for x in two)


def per_episode(dynamics, lead: int, shape: tuple) -> object:
    """Dynamics whose leaves lead with ``lead`` axes, shape[:lead] (say, each variant's arm),
    broadcast to lead with ``shape`` (say, each episode of each variant); None stays None."""
    def grow(x):
        x = x.reshape(*x.shape[:lead], *[1] * (len(shape) - lead), *x.shape[lead:])
        return jnp.broadcast_to(x, (*shape, *x.shape[len(shape):]))
    return jax.tree.map(grow, dynamics)


def _resets(env: Env, keys: jax.Array, dynamics) -> object:
    """Episodes reset from ``keys`` (any shape), in ``dynamics`` (leaves led by that shape) if given."""
    flat = lambda x: x.reshape(keys.size, *x.shape[keys.ndim:])
    states = jax.vmap(functools.partial(reset, env))(flat(keys), jax.tree.map(flat, dynamics))
    return jax.tree.map(lambda x: x.reshape(*keys.shape, *x.shape[1:]), states)


def lockstep(env: Env, keys: Sequence[jax.Array], policies: Sequence[Callable], steps: int,
             records: Sequence[Callable], dynamics: Sequence | None = None) -> list:
    """``rollout`` of several batches of episodes at once, one batched env step for all of them
    per action, so a program of many policies pays the env's latency (and its compile) once.
    Batch i: episode keys keys[i] of any shape; policies[i](obs, keys) -> actions and
    records[i](obs, action, next_obs), both over those leading axes; its episodes in the env's
    dynamics, or in dynamics[i] (leaves led by the keys' shape) where given. Each episode is
    rollout's, key for key. Returns each batch's records stacked on a leading axis of ``steps``."""
    resets, keys = zip(*map(_split, keys))
    envs = [_resets(env, r, d) for r, d in zip(resets, dynamics or [None] * len(resets))]

    def body(carry, _):
        envs, keys = carry
        keys, k_act = zip(*map(_split, keys))
        actions = [policy(e.obs, k) for policy, e, k in zip(policies, envs, k_act)]
        nxt = step_batched(env, envs, actions)
        return (nxt, keys), [rec(e.obs, a, n.obs) for rec, e, a, n in zip(records, envs, actions, nxt)]

    return jax.lax.scan(body, (envs, keys), None, steps)[1]


def random_policy(env: Env) -> Policy:
    return lambda obs, key: jax.random.randint(key, (), 0, env.num_actions)


def as_transitions(obs, actions, next_obs) -> Transition:
    """Records of lockstep episodes, (T, ..., episodes, ...), as transitions (..., episodes * T, ...),
    episode after episode; task and reward left at zero."""
    lead = actions.shape[1:-1]
    # (T, ..., E, ...) -> (..., E, T, ...) -> (..., E * T, ...)
    flat = lambda x: jnp.moveaxis(x, 0, len(lead) + 1).reshape(*lead, -1, *x.shape[len(lead) + 2:])
    actions = flat(actions)
    zeros = jnp.zeros(actions.shape, jnp.int32)
    return Transition(flat(obs), actions, flat(next_obs), zeros, zeros * 0.0)


def transitions(env: Env, key: jax.Array, policy: Policy, episodes: int) -> Transition:
    """``episodes`` full episodes from each key as transitions with leaves (*key.shape, episodes * T,
    ...), all in lockstep; task and reward are left at zero for the caller's tasks."""
    keys = jax.vmap(lambda k: jax.random.split(k, episodes))(key.reshape(-1)).reshape(*key.shape, episodes)
    for _ in range(keys.ndim):
        policy = jax.vmap(policy)
    records = lockstep(env, [keys], [policy], env.episode_length, [step_transition])
    return as_transitions(*records[0])


@functools.partial(jax.jit, static_argnums=(0, 2), compiler_options=RUN_ONCE)
def random_transitions(env: Env, key: jax.Array, episodes: int) -> Transition:
    """Transitions of a uniformly random policy from each key: leaves (*key.shape, episodes * T, ...)."""
    return transitions(env, key, random_policy(env), episodes)
