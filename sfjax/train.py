"""The training loop, pure: ``make_train`` returns one agent's Phase, ``make_program`` the chunk
of several phases run in lockstep.

One chunk is ``cfg.eval_every`` environment steps followed by a greedy evaluation: a scan over
episodes, each a scan over T steps. The evaluation also keeps seed 0's first greedy episode of
each task step by step (a ``Trace``: states, rewards, phi^T w, GPI's skill), which
``sfjax.show`` draws. A step is act (each agent), one env step batched over every
agent of every phase, learn (store, sample, update). The Python driver (``sfjax.runner``) calls
the compiled chunk repeatedly, vmapped over seeds and loss-weight variants, and reports between.

One code path serves every phase, by configuration:
- library: the family is the library, each task uses only its own skill (identity mask);
- transfer: phi and Psi frozen (cfg.train == "w"), new task vectors, GPI over all skills;
- fine-tuning (cfg.train == "finetune"): transfer plus one new skill per task, trained by L_SF
  and started as a copy of a library skill, so that acting by GPI starts from the GPI policy;
- from scratch: a library phase whose "library" is the transfer family itself.
Fixed cadences (episode reset, target copy, learning start) are arithmetic on the step count,
not per-seed conds, which vmap would turn into both branches.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from sfjax import buffer as buffer_lib
from sfjax import rollout
from sfjax import tasks as tasks_lib
from sfjax.agent import Agent, make_agent
from sfjax.config import Config, LossWeights
from sfjax.envs.base import Env


@struct.dataclass
class TrainState:
    params: dict
    target_params: dict
    opt_state: optax.OptState
    buffer: buffer_lib.Buffer
    env: Any  # the env value's state
    task: jax.Array  # index of the current episode's task
    family: tasks_lib.Task  # the tasks acted on: data, so that groups on other tasks of one shape share a program
    key: jax.Array
    step: jax.Array
    w_stats: Any = None  # the running sums of an lstsq fit of w (Agent.fit_w), or None


class Trace(NamedTuple):
    """The first greedy evaluation episode of each task, step by step (for ``sfjax.show``)."""

    obs: jax.Array  # (num_tasks, T + 1, obs_dim): the states, the first one the reset
    reward: jax.Array  # (num_tasks, T)
    predicted: jax.Array  # (num_tasks, T): phi(s, a)^T w, the agent's own reward prediction
    skill: jax.Array  # (num_tasks, T): the skill GPI acted by, -1 where a task may use one skill only


class ChunkMetrics(NamedTuple):
    episode_return: jax.Array  # (episodes,)
    episode_task: jax.Array  # (episodes,)
    losses: jax.Array  # (episodes, 3): mean L_r, L_aux, L_SF over each episode
    eval_return: jax.Array  # (2, num_tasks): greedy policy, then uniformly random policy
    trace: Trace | None = None  # the evaluation's traced episodes of seed 0 only: leading axis (variants,)


class Phase(NamedTuple):
    """One agent's training, as the pieces a program interleaves (``make_program``): per episode
    ``begin_episode``, per step ``act``, the env step (batched over every agent of the program),
    ``learn``; per chunk an evaluation, whose episodes step in lockstep too. Each piece is a
    function of one agent's state."""

    agent: Agent
    env: Env
    family: tasks_lib.Task  # the tasks acted on, unless init is given others of the same shape
    skill_mask: jax.Array
    init: Callable[..., TrainState]  # (key, params=None, family=None) -> TrainState
    begin_episode: Callable[[TrainState], TrainState]
    act: Callable[[TrainState], tuple[TrainState, jax.Array, jax.Array]]  # -> (state, action, sample key)
    learn: Callable[..., tuple[TrainState, tuple[jax.Array, jax.Array]]]  # (state, next env, action, key, weights)
    # the greedy evaluation after each chunk, stepped in lockstep as training is:
    begin_eval: Callable[[TrainState], tuple[TrainState, tuple]]  # -> (state, (key, task, epsilon) per episode)
    eval_act: Callable[..., jax.Array]  # (state, obs, key, task, epsilon) -> action, for one episode
    eval_reward: Callable[..., jax.Array]  # (state, next obs, task) -> reward, for one episode
    end_eval: Callable[[jax.Array], jax.Array]  # episode returns -> mean per task (2, num_tasks)
    traced: np.ndarray  # the evaluation episodes a Trace keeps: the first greedy one of each task


def identity_mask(n: int) -> jax.Array:
    return jnp.eye(n, dtype=bool)


def make_train(cfg: Config, env: Env, library: tasks_lib.Task, family: tasks_lib.Task,
               skill_mask: jax.Array) -> Phase:
    """library: the skills' tasks (reward features come from them); family: the tasks acted on;
    skill_mask: (num_tasks, num_skills [+ num_tasks when fine-tuning]), which skills each task's
    policy may use."""
    T = env.episode_length
    for name in ("eval_every", "target_period"):  # both act at episode starts
        if getattr(cfg, name) % T:
            raise ValueError(f"{name} ({getattr(cfg, name)}) must be a multiple of the episode length {T}")
    num_tasks = tasks_lib.num_tasks(family)
    agent = make_agent(cfg, env, library, num_tasks)
    if skill_mask.shape != (num_tasks, agent.num_heads):
        raise ValueError(f"skill_mask has shape {skill_mask.shape}, expected {(num_tasks, agent.num_heads)}")
    task_at = lambda tasks, i: jax.tree.map(lambda x: x[i], tasks)

    policy = lambda params, task, epsilon: agent.policy(params, skill_mask, task, epsilon)

    def init(key: jax.Array, params: dict | None = None, tasks: tasks_lib.Task | None = None) -> TrainState:
        k_params, k_env, k_state = jax.random.split(key, 3)
        if params is None:
            params = agent.init_params(k_params)
        return TrainState(
            params=params,
            target_params=params,
            opt_state=agent.optimizer.init(params),
            buffer=buffer_lib.init(cfg.buffer_size, env.obs_dim),
            env=env.reset(k_env),  # replaced at the first episode start
            task=jnp.zeros((), jnp.int32),
            family=jax.tree.map(jnp.asarray, family if tasks is None else tasks),
            key=k_state,
            step=jnp.zeros((), jnp.int32),
            w_stats=agent.init_w_stats(),
        )

    def act(ts: TrainState):
        key, k_act, k_sample = jax.random.split(ts.key, 3)
        warmup = ts.step < cfg.learning_starts  # act uniformly and do not learn yet
        action = policy(ts.params, ts.task, jnp.where(warmup, 1.0, cfg.epsilon))(ts.env.obs, k_act)
        return ts.replace(key=key), action, k_sample

    def begin_episode(ts: TrainState) -> TrainState:
        key, k_reset, k_task = jax.random.split(ts.key, 3)
        copy = ts.step % cfg.target_period == 0
        target = jax.tree.map(lambda p, t: jnp.where(copy, p, t), ts.params, ts.target_params)
        return ts.replace(env=env.reset(k_reset), task=jax.random.randint(k_task, (), 0, num_tasks),
                          target_params=target, key=key)

    def learn(ts: TrainState, next_env, action, key, weights: LossWeights):
        """Store the transition, sample a batch, update (kept only after warm-up)."""
        warmup = ts.step < cfg.learning_starts
        reward = tasks_lib.reward(task_at(ts.family, ts.task), next_env.obs, env)
        transition = buffer_lib.Transition(ts.env.obs, action, next_env.obs, ts.task, reward)
        buf = buffer_lib.add(ts.buffer, transition)
        batch = buffer_lib.sample(buf, key, cfg.batch_size)
        params, opt_state, parts = agent.update(ts.params, ts.target_params, ts.opt_state, batch, weights)
        keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(warmup, o, n), new, old)
        params, stats = keep(params, ts.params), ts.w_stats
        if agent.fits_w_by_lstsq:  # every transition counts, the random warm-up's too
            params, stats = agent.fit_w(params, stats, transition)
        ts = ts.replace(params=params, opt_state=keep(opt_state, ts.opt_state), w_stats=stats,
                        buffer=buf, env=next_env, step=ts.step + 1)
        return ts, (reward, parts)

    def begin_eval(ts: TrainState):
        """The evaluation's episodes, cfg.eval_episodes per task, greedy then uniformly random:
        each one's key, task and epsilon, flat (2 * num_tasks * eval_episodes,)."""
        key, k_eval = jax.random.split(ts.key)
        keys = jax.random.split(k_eval, (2, num_tasks, cfg.eval_episodes))
        task_ids = jnp.broadcast_to(jnp.arange(num_tasks)[None, :, None], keys.shape[:3])
        eps = jnp.broadcast_to(jnp.array([0.0, 1.0])[:, None, None], keys.shape[:3])
        return ts.replace(key=key), (keys.reshape(-1), task_ids.reshape(-1), eps.reshape(-1))

    def eval_act(ts: TrainState, obs, key, task, epsilon):
        return policy(ts.params, task, epsilon)(obs, key)

    def eval_reward(ts: TrainState, next_obs, task):
        return tasks_lib.reward(task_at(ts.family, task), next_obs, env)

    def end_eval(returns):
        """Episode returns (2 * num_tasks * eval_episodes,) -> mean per task (2, num_tasks)."""
        return returns.reshape(2, num_tasks, cfg.eval_episodes).mean(-1)

    return Phase(agent=agent, env=env, family=family, skill_mask=skill_mask, init=init, begin_episode=begin_episode, act=act,
                 learn=learn, begin_eval=begin_eval, eval_act=eval_act, eval_reward=eval_reward, end_eval=end_eval,
                 traced=np.arange(num_tasks) * cfg.eval_episodes)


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
        acted = [over_agents(p.act)(s) for p, s in zip(phases, states)]
        next_envs = rollout.step_batched(env, [ts.env for ts, _, _ in acted], [a for _, a, _ in acted])
        out = [over_agents(p.learn, weighted=True)(ts, nxt, action, key, w)
               for p, (ts, action, key), nxt, w in zip(phases, acted, next_envs, weights)]
        return tuple(ts for ts, _ in out), tuple(o for _, o in out)

    def episode(states, weights):
        states = tuple(over_agents(p.begin_episode)(s) for p, s in zip(phases, states))
        tasks = tuple(s.task for s in states)
        states, outs = jax.lax.scan(lambda s, _: step(s, weights), states, None, T)
        return states, tuple((r.sum(0), task, q.mean(0)) for (r, q), task in zip(outs, tasks))

    def evaluate(states):
        """Every phase's evaluation episodes, one batched env step for all of them per action
        (``rollout.lockstep``): their returns, and each phase's Trace of seed 0."""
        begun = [over_agents(p.begin_eval)(s) for p, s in zip(phases, states)]
        states = tuple(ts for ts, _ in begun)
        # f(state, *per-episode args) over (variant, seed, episode), the state shared by its episodes
        per_episode = lambda f, n: jax.vmap(jax.vmap(jax.vmap(f, in_axes=(None,) + (0,) * n)))

        def policy(p, ts, task, eps):
            return lambda obs, keys: per_episode(p.eval_act, 4)(ts, obs, keys, task, eps)

        def record(p, ts, task):  # the rewards, and the traced episodes' steps
            return lambda obs, action, nxt: (per_episode(p.eval_reward, 2)(ts, nxt, task),
                                             obs[:, 0, p.traced], action[:, 0, p.traced], nxt[:, 0, p.traced])

        episodes = [(p, ts, keys, task, eps) for p, ts, (_, (keys, task, eps)) in zip(phases, states, begun)]
        out = rollout.lockstep(env, [keys for _, _, keys, _, _ in episodes],
                               [policy(p, ts, task, eps) for p, ts, _, task, eps in episodes], T,
                               [record(p, ts, task) for p, ts, _, task, _ in episodes])
        returns = [over_agents(p.end_eval)(jnp.moveaxis(r, 0, -1).sum(-1)) for p, (r, _, _, _) in zip(phases, out)]
        traces = [_trace(p, ts.params, obs, actions, nxt[-1], r[:, :, 0, p.traced], task[:, 0, p.traced])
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
