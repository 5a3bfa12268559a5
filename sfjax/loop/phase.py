"""The training loop, pure: ``make_train`` returns one agent's Phase (``sfjax.loop.compiled`` runs
several in lockstep, one chunk a call).

One chunk is ``cfg.eval_every`` environment steps followed by a greedy evaluation: a scan over
episodes, each a scan over T steps. The evaluation also keeps seed 0's first greedy episode of
each task step by step (a ``Trace``: states, rewards, phi^T w, GPI's skill), which
``sfjax.views.show`` draws. A step is act (each agent), one env step batched over every
agent of every phase, learn (store, sample, update). The Python driver (``sfjax.loop.driver``) calls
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

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from sfjax import tasks as tasks_lib
from sfjax.config import Config, LossWeights
from sfjax.envs import base as env_lib
from sfjax.envs.base import Env
from sfjax.learning import buffer as buffer_lib
from sfjax.learning.agent import Agent, make_agent, skill_mask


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
    dynamics: Any = None  # the env's dynamics as data (``Env.dynamics`` of an arm of its shape), or None: its own


class Trace(NamedTuple):
    """The first greedy evaluation episode of each task, step by step (for ``sfjax.views.show``)."""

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


class Training(NamedTuple):
    """One agent's training, each piece a function of its state: per episode ``begin_episode``,
    per step ``act``, the env step (batched over every agent of the program), ``learn``."""

    init: Callable[..., TrainState]  # (key, params=None, family=None, dynamics=None) -> TrainState
    begin_episode: Callable[[TrainState], TrainState]
    act: Callable[[TrainState], tuple[TrainState, jax.Array, jax.Array]]  # -> (state, action, sample key)
    learn: Callable[..., tuple[TrainState, tuple[jax.Array, jax.Array]]]  # (state, next env, action, key, weights)


class Evaluation(NamedTuple):
    """The greedy evaluation after each chunk, its episodes stepped in lockstep as training's are."""

    begin: Callable[[TrainState], tuple[TrainState, tuple]]  # -> (state, (key, task, epsilon) per episode)
    act: Callable[..., jax.Array]  # (state, obs, key, task, epsilon) -> action, for one episode
    reward: Callable[..., jax.Array]  # (state, next obs, task) -> reward, for one episode
    end: Callable[[jax.Array], jax.Array]  # episode returns -> mean per task (2, num_tasks)
    traced: np.ndarray  # the episodes a Trace keeps: the first greedy one of each task


@dataclasses.dataclass(frozen=True)
class Phase:
    """One agent's training and evaluation, as the pieces a program interleaves (``make_program``).
    A value: its agent, its skill mask's kind and its tasks' shape; phases equal in these build the
    same program, so a static argument of jit (the tasks themselves are data of its state)."""

    agent: Agent
    mask: str  # learning.agent.MASKS: "own" (each task its own skill) or "gpi"
    goal_terms: int  # the tasks' shape beyond their number (the agent's): goal terms per task
    family: tasks_lib.Task = dataclasses.field(compare=False)  # the tasks acted on, unless init is given others
    training: Training = dataclasses.field(compare=False)
    evaluation: Evaluation = dataclasses.field(compare=False)

    @property
    def env(self) -> Env:
        return self.agent.env

    @property
    def skill_mask(self) -> jax.Array:
        return skill_mask(self.agent, self.mask)


def make_train(cfg: Config, env: Env, library: tasks_lib.Task, family: tasks_lib.Task, mask: str) -> Phase:
    """library: the skills' tasks (reward features come from them); family: the tasks acted on;
    mask: which skills each task's policy may use (``learning.agent.MASKS``)."""
    T = env.episode_length
    for name in ("eval_every", "target_period"):  # both act at episode starts
        if getattr(cfg, name) % T:
            raise ValueError(f"{name} ({getattr(cfg, name)}) must be a multiple of the episode length {T}")
    num_tasks = tasks_lib.num_tasks(family)
    agent = make_agent(cfg, env, library, num_tasks)
    mask_array = skill_mask(agent, mask)
    policy = lambda params, task, epsilon: agent.policy(params, mask_array, task, epsilon)
    return Phase(agent, mask, family.num_goal_terms, family, _training(cfg, env, agent, policy, family),
                 _evaluation(cfg, env, policy, num_tasks))


def _task_at(tasks: tasks_lib.Task, i: jax.Array) -> tasks_lib.Task:
    return jax.tree.map(lambda x: x[i], tasks)


def _training(cfg: Config, env: Env, agent: Agent, policy: Callable, family: tasks_lib.Task) -> Training:
    num_tasks = tasks_lib.num_tasks(family)

    def init(key: jax.Array, params: dict | None = None, tasks: tasks_lib.Task | None = None,
             dynamics: Any = None) -> TrainState:
        k_params, k_env, k_state = jax.random.split(key, 3)
        if params is None:
            params = agent.init_params(k_params)
        return TrainState(
            params=params,
            target_params=params,
            opt_state=agent.optimizer.init(params),
            buffer=buffer_lib.init(cfg.buffer_size, env.obs_dim),
            env=env_lib.reset(env, k_env, dynamics),  # replaced at the first episode start
            task=jnp.zeros((), jnp.int32),
            family=jax.tree.map(jnp.asarray, family if tasks is None else tasks),
            key=k_state,
            step=jnp.zeros((), jnp.int32),
            w_stats=agent.init_w_stats(),
            dynamics=dynamics,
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
        return ts.replace(env=env_lib.reset(env, k_reset, ts.dynamics), task=jax.random.randint(k_task, (), 0, num_tasks),
                          target_params=target, key=key)

    def learn(ts: TrainState, next_env, action, key, weights: LossWeights):
        """Store the transition, sample a batch, update (kept only after warm-up)."""
        warmup = ts.step < cfg.learning_starts
        reward = tasks_lib.reward(_task_at(ts.family, ts.task), next_env.obs, env)
        transition = buffer_lib.Transition(ts.env.obs, action, next_env.obs, ts.task, reward)
        buf = buffer_lib.add(ts.buffer, transition)
        batch = buffer_lib.sample(buf, key, cfg.batch_size)
        params, opt_state, parts = agent.update(ts.params, ts.target_params, ts.opt_state, batch, weights)
        keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(warmup, o, n), new, old)
        params, stats = keep(params, ts.params), ts.w_stats
        if agent.fits_w_by_lstsq:  # the warm-up's transitions are collected; w' is fitted from learning_starts on
            fitted, stats = agent.fit_w(params, stats, transition)
            params = keep(fitted, params)
        ts = ts.replace(params=params, opt_state=keep(opt_state, ts.opt_state), w_stats=stats,
                        buffer=buf, env=next_env, step=ts.step + 1)
        return ts, (reward, parts)

    return Training(init, begin_episode, act, learn)


def _evaluation(cfg: Config, env: Env, policy: Callable, num_tasks: int) -> Evaluation:
    def begin(ts: TrainState):
        """The evaluation's episodes, cfg.eval_episodes per task, greedy then uniformly random:
        each one's key, task and epsilon, flat (2 * num_tasks * eval_episodes,)."""
        key, k_eval = jax.random.split(ts.key)
        keys = jax.random.split(k_eval, (2, num_tasks, cfg.eval_episodes))
        task_ids = jnp.broadcast_to(jnp.arange(num_tasks)[None, :, None], keys.shape[:3])
        eps = jnp.broadcast_to(jnp.array([0.0, 1.0])[:, None, None], keys.shape[:3])
        return ts.replace(key=key), (keys.reshape(-1), task_ids.reshape(-1), eps.reshape(-1))

    def act(ts: TrainState, obs, key, task, epsilon):
        return policy(ts.params, task, epsilon)(obs, key)

    def reward(ts: TrainState, next_obs, task):
        return tasks_lib.reward(_task_at(ts.family, task), next_obs, env)

    def end(returns):
        """Episode returns (2 * num_tasks * eval_episodes,) -> mean per task (2, num_tasks)."""
        return returns.reshape(2, num_tasks, cfg.eval_episodes).mean(-1)

    return Evaluation(begin, act, reward, end, traced=np.arange(num_tasks) * cfg.eval_episodes)
