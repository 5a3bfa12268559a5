"""The compiled side of the loop: groups of agents (``Group``: one Phase, its agents on the vmapped
variant axis, differing by data alone: loss weights, tasks, the env's dynamics) and the one
program that steps every group of a run in lockstep, a chunk of training and evaluation a call,
vmapped over (variant, seed).

Every step, all agents act, one batched env step moves them all, and all learn: the program pays
the env's latency once per step however many groups it holds; the evaluation's episodes step in
lockstep too (``rollout.lockstep``). Phases are values, so jit's own cache serves a program built
again from equal ones (``init``, ``chunk``); ``merge_groups`` joins groups that differ by their
tasks alone, so that a program runs as few as it can.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import Config, LossWeights
from sfjax.loop import rollout
from sfjax.loop.compile_time import RUN_ONCE
from sfjax.loop.phase import ChunkMetrics, Phase, Trace


def over_agents(f: Callable, per_variant: int = 0) -> Callable:
    """f of one agent's state, vmapped over (variant, seed); f's last ``per_variant`` arguments
    (say, the loss weights) have a variant axis only."""
    if not per_variant:
        return jax.vmap(jax.vmap(f))
    return jax.vmap(lambda *args: jax.vmap(lambda *a: f(*a, *args[-per_variant:]))(*args[:-per_variant]))


def stack_variants(trees: Sequence) -> Any:
    """Trees of one shape (say, each variant's parameters) stacked on a new leading variant axis."""
    return jax.tree.map(lambda *xs: np.stack(xs), *trees)


def make_program(phases: Sequence[Phase]) -> Callable:
    """The chunk of every phase at once: (states, weights) -> (states, metrics), tuples with one
    entry per phase, each with leading axes (variants, seeds). Every step, all agents act, one
    batched env step moves them all, and all learn: the program pays the env's latency once per
    step however many groups of agents it holds."""
    env, cfg = phases[0].env, phases[0].agent.cfg
    if any(p.env is not env or (p.agent.cfg.eval_every, p.agent.cfg.fast_compile) != (cfg.eval_every, cfg.fast_compile)
           for p in phases):
        raise ValueError("phases of one program need the same env value, eval_every and fast_compile")
    T = env.episode_length

    def step(states, weights):
        acted = [over_agents(p.training.act)(s) for p, s in zip(phases, states)]
        next_envs = rollout.step_batched(env, [ts.env for ts, _, _ in acted], [a for _, a, _ in acted])
        out = [over_agents(p.training.learn, per_variant=1)(ts, nxt, action, key, w)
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
                               [record(p, ts, task) for p, ts, _, task, _ in episodes],
                               [rollout.per_episode(ts.dynamics, 2, keys.shape) for _, ts, keys, _, _ in episodes])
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


def stack_weights(weights: Sequence[LossWeights]) -> LossWeights:
    return jax.tree.map(lambda *xs: jnp.asarray(xs, jnp.float32), *weights)


@dataclasses.dataclass
class Group:
    """Agents that share one Phase (a config, its tasks' shape and skills), on the vmapped variant
    axis; they differ by their loss weights, their tasks and their env's dynamics only."""

    agents: list[config.AgentId]
    phase: Phase
    weights: LossWeights  # stacked: leading axis (variants,)
    params: dict | None = None  # starting parameters, leading axes (variants, seeds), or None: fresh
    families: tasks_lib.Task | None = None  # each variant's tasks (leading axis variants), or None: the phase's
    dynamics: Any = None  # each variant's env dynamics (``Env.dynamics``, leading axis variants), or None: the env's

    def __post_init__(self):
        if self.families is None:
            self.families = jax.tree.map(lambda x: np.broadcast_to(x, (len(self.agents), *np.shape(x))), self.phase.family)


def groups_by_config(configs: dict[config.AgentId, Config], make_phase: Callable[[Config], Phase],
                     start: Callable[[config.AgentId, Phase], dict] | None = None,
                     dynamics: Callable[[config.AgentId], Any] | None = None) -> list[Group]:
    """One Group per distinct program (``config.program_config``): configs maps agent -> config,
    whose loss weights become the agent's variant; ``start``, if given, gives each agent's starting
    params (leading seed axis) from its id and its group's phase (the agent built once, there);
    ``dynamics``, if given, each agent's env dynamics (``Env.dynamics`` of an env of the phase's shape)."""
    by_cfg: dict[Config, list[config.AgentId]] = {}
    for agent, cfg in configs.items():
        by_cfg.setdefault(config.program_config(cfg), []).append(agent)
    groups = []
    for cfg, agents in by_cfg.items():
        phase = make_phase(cfg)
        params = None if start is None else stack_variants([start(a, phase) for a in agents])
        arms = None if dynamics is None else stack_variants([dynamics(a) for a in agents])
        groups.append(Group(agents, phase, stack_weights([config.loss_weights(configs[a]) for a in agents]), params,
                            dynamics=arms))
    return groups


def merge_groups(groups: Sequence[Group]) -> list[Group]:
    """Groups that differ by their tasks only (one config, the same skills, skill mask and start
    kind; tasks of one shape) as one group: say, the goal and speed transfers of one library, or
    their learners from scratch, whose "library" is their own family: learnt features use only
    its size, reward features its rewards."""
    by_key: dict = {}
    for g in groups:
        by_key.setdefault((g.phase, g.params is None, g.dynamics is None), []).append(g)
    cat = lambda trees: None if trees[0] is None else jax.tree.map(lambda *xs: np.concatenate(xs), *trees)
    return [gs[0] if len(gs) == 1 else
            Group([a for g in gs for a in g.agents], gs[0].phase, cat([g.weights for g in gs]), cat([g.params for g in gs]),
                  cat([g.families for g in gs]), cat([g.dynamics for g in gs])) for gs in by_key.values()]


@functools.partial(jax.jit, static_argnums=0, compiler_options=RUN_ONCE)
def init(phases: tuple[Phase, ...], keys: tuple, params: tuple, families: tuple, dynamics: tuple) -> tuple:
    """Every group's states over (variant, seed), in one program: fresh parameters where a group's
    ``params`` is None, the env's own dynamics where its ``dynamics`` is."""
    return tuple(over_agents(p.training.init, per_variant=2)(k, ps, f, d)
                 for p, k, ps, f, d in zip(phases, keys, params, families, dynamics))


@functools.partial(jax.jit, static_argnums=0, donate_argnums=1)
def chunk(phases: tuple[Phase, ...], states: tuple, weights: tuple):
    """One chunk of every phase's group at once (``make_program``), its input states donated."""
    return make_program(phases)(states, weights)


# the same program by LLVM at level 1, for Config.fast_compile ("chunk" in compile times too)
fast_chunk = jax.jit(chunk.__wrapped__, static_argnums=0, donate_argnums=1, compiler_options=RUN_ONCE)


def chunk_of(phases: tuple[Phase, ...]) -> Callable:
    """The jitted chunk of these phases: ``fast_chunk`` where their configs ask for a fast compile."""
    return fast_chunk if phases[0].agent.cfg.fast_compile else chunk
