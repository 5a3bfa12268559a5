"""One program of several phases (``train.make_train``) stepping in lockstep: one chunk of every
agent's training and evaluation, vmapped over (variant, seed).

Every step, all agents act, one batched env step moves them all, and all learn: the program pays
the env's latency once per step however many groups of agents it holds. The evaluation's
episodes step in lockstep too (``rollout.lockstep``).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import tasks as tasks_lib
from sfjax.learning.agent import Agent
from sfjax.loop import rollout
from sfjax.loop.phase import ChunkMetrics, Phase, Trace

_JITTED: dict = {}  # program key -> its jitted function, for the process's lifetime


def digest(tree) -> tuple:
    """A pytree's arrays as hashable bytes: constants a program folds in (rewards, masks)."""
    return tuple((np.shape(x), np.asarray(x).tobytes()) for x in jax.tree.leaves(tree))


def agent_key(agent: Agent, mask: jax.Array) -> tuple:
    """What a program built on ``agent`` acting by ``mask`` folds in: its config, env, skills (their
    rewards where reward features read them, their shape otherwise), the mask, its tasks' count."""
    skills = digest(agent.library) if agent.reads_library_rewards else tasks_lib.shape(agent.library)
    return agent.cfg, agent.env, skills, digest(mask), agent.num_tasks


def phase_key(phase: Phase) -> tuple:
    """Phases of one key build the same program (their tasks are data of one shape)."""
    return (*agent_key(phase.agent, phase.skill_mask), tasks_lib.shape(phase.family))


def jitted(key: tuple, build: Callable[[], Callable], **jit_args) -> Callable:
    """``jax.jit(build(), **jit_args)``, built once per key in a process: a program built again
    from equal phases is the same function, so JAX's in-memory cache serves it instead of a new
    trace, lowering and compile (or persistent-cache load)."""
    key = (key, tuple(sorted(jit_args.items())))
    if key not in _JITTED:
        _JITTED[key] = jax.jit(build(), **jit_args)
    return _JITTED[key]


def over_agents(f: Callable, weighted: bool = False) -> Callable:
    """f of one agent's state, vmapped over (variant, seed). With ``weighted``, f's last argument
    (the loss weights) has a variant axis only."""
    if not weighted:
        return jax.vmap(jax.vmap(f))
    return jax.vmap(lambda *args: jax.vmap(lambda *a: f(*a, args[-1]))(*args[:-1]))


def stack_variants(trees: Sequence) -> Any:
    """Trees of one shape (say, each variant's parameters) stacked on a new leading variant axis."""
    return jax.tree.map(lambda *xs: np.stack(xs), *trees)


def make_program(phases: Sequence[Phase]) -> Callable:
    """The chunk of every phase at once: (states, weights) -> (states, metrics), tuples with one
    entry per phase, each with leading axes (variants, seeds). Every step, all agents act, one
    batched env step moves them all, and all learn: the program pays the env's latency once per
    step however many groups of agents it holds."""
    env, cfg = phases[0].env, phases[0].agent.cfg
    if any(p.env is not env or p.agent.cfg.eval_every != cfg.eval_every for p in phases):
        raise ValueError("phases of one program need the same env value and eval_every")
    T = env.episode_length

    def step(states, weights):
        acted = [over_agents(p.training.act)(s) for p, s in zip(phases, states)]
        next_envs = rollout.step_batched(env, [ts.env for ts, _, _ in acted], [a for _, a, _ in acted])
        out = [over_agents(p.training.learn, weighted=True)(ts, nxt, action, key, w)
               for p, (ts, action, key), nxt, w in zip(phases, acted, next_envs, weights)]
        return tuple(ts for ts, _ in out), tuple(o for _, o in out)

    def episode(states, weights):
        states = tuple(over_agents(p.training.begin_episode)(s) for p, s in zip(phases, states))
        tasks = tuple(s.task for s in states)
        states, outs = jax.lax.scan(lambda s, _: step(s, weights), states, None, T)
        return states, tuple((r.sum(0), task, q.mean(0)) for (r, q), task in zip(outs, tasks))

    def evaluate(states):
        """Every phase's evaluation episodes, one batched env step for all of them per action
        (``rollout.lockstep``): their returns, and each phase's Trace of seed 0."""
        begun = [over_agents(p.evaluation.begin)(s) for p, s in zip(phases, states)]
        states = tuple(ts for ts, _ in begun)
        # f(state, *per-episode args) over (variant, seed, episode), the state shared by its episodes
        per_episode = lambda f, n: jax.vmap(jax.vmap(jax.vmap(f, in_axes=(None,) + (0,) * n)))

        def policy(p, ts, task, eps):
            return lambda obs, keys: per_episode(p.evaluation.act, 4)(ts, obs, keys, task, eps)

        def record(p, ts, task):  # the rewards, and the traced episodes' steps
            return lambda obs, action, nxt: (per_episode(p.evaluation.reward, 2)(ts, nxt, task),
                                             obs[:, 0, p.evaluation.traced], action[:, 0, p.evaluation.traced], nxt[:, 0, p.evaluation.traced])

        episodes = [(p, ts, keys, task, eps) for p, ts, (_, (keys, task, eps)) in zip(phases, states, begun)]
        out = rollout.lockstep(env, [keys for _, _, keys, _, _ in episodes],
                               [policy(p, ts, task, eps) for p, ts, _, task, eps in episodes], T,
                               [record(p, ts, task) for p, ts, _, task, _ in episodes])
        returns = [over_agents(p.evaluation.end)(jnp.moveaxis(r, 0, -1).sum(-1)) for p, (r, _, _, _) in zip(phases, out)]
        traces = [_trace(p, ts.params, obs, actions, nxt[-1], r[:, :, 0, p.evaluation.traced], task[:, 0, p.evaluation.traced])
                  for (p, ts, _, task, _), (r, obs, actions, nxt) in zip(episodes, out)]
        return states, returns, traces

    def chunk(states, weights):
        states, per_episode = jax.lax.scan(lambda s, _: episode(s, weights), states, None, cfg.eval_every // T)
        states, returns, traces = evaluate(states)
        metrics = tuple(ChunkMetrics(*(jnp.moveaxis(x, 0, 2) for x in m), e, t)
                        for m, e, t in zip(per_episode, returns, traces))
        return states, metrics

    return chunk


def _trace(phase: Phase, params: dict, obs, actions, last_obs, rewards, task) -> Trace:
    """Seed 0's traced episodes from the evaluation scan's records: obs (T, variants, n, obs_dim),
    actions and rewards (T, variants, n), last_obs (variants, n, obs_dim), task (variants, n);
    params with leading axes (variants, seeds)."""
    steps_last = lambda x: jnp.moveaxis(x, 0, 2)  # (T, variants, n, ...) -> (variants, n, T, ...)
    states = jnp.concatenate([steps_last(obs), last_obs[:, :, None]], axis=2)  # (variants, n, T + 1, obs_dim)
    annotate = lambda params, *episode: phase.agent.annotate(params, phase.skill_mask, *episode)
    per_episode = jax.vmap(jax.vmap(annotate, in_axes=(None, 0, 0, 0, 0)))
    predicted, skill = per_episode(jax.tree.map(lambda x: x[:, 0], params), task, states[:, :, :-1], steps_last(actions),
                                   states[:, :, 1:])
    return Trace(states, steps_last(rewards), predicted, skill)
