"""The training loop, pure: ``make_train`` returns ``init`` and ``run_chunk``.

One chunk is ``cfg.eval_every`` environment steps followed by a greedy evaluation: a scan over
episodes, each a scan over T steps. The Python driver (``sfjax.runner``) calls the compiled
chunk repeatedly, vmapped over seeds and loss-weight variants, and reports between chunks.

One code path serves three phases, by configuration:
- library: the family is the library, each task uses only its own skill (identity mask);
- transfer: phi and Psi frozen (cfg.train == "w"), new task vectors, GPI over all skills;
- fine-tuning (cfg.train == "finetune"): transfer plus one new skill per task, trained by L_SF
  and started as a copy of a library skill, so that acting by GPI starts from the GPI policy;
- from scratch: a library phase whose "library" is the transfer family itself.
Fixed cadences (episode reset, target copy, learning start) are arithmetic on the step count,
not per-seed conds, which vmap would turn into both branches.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from sfjax import buffer as buffer_lib
from sfjax import losses, networks
from sfjax import tasks as tasks_lib
from sfjax.config import Config, LossWeights
from sfjax.envs import reacher

T = reacher.EPISODE_LENGTH


@struct.dataclass
class TrainState:
    params: dict
    target_params: dict
    opt_state: optax.OptState
    buffer: buffer_lib.Buffer
    env: reacher.State
    task: jax.Array  # index of the current episode's task
    key: jax.Array
    step: jax.Array


class ChunkMetrics(NamedTuple):
    episode_return: jax.Array  # (episodes,)
    episode_task: jax.Array  # (episodes,)
    losses: jax.Array  # (episodes, 3): mean L_r, L_aux, L_SF over each episode
    eval_return: jax.Array  # (2, num_tasks): greedy policy, then uniformly random policy


class Phase(NamedTuple):
    init: Callable[..., TrainState]
    run_chunk: Callable[[TrainState, LossWeights], tuple[TrainState, ChunkMetrics]]
    evaluate: Callable[[dict, jax.Array], jax.Array]
    act: Callable[..., jax.Array]  # (params, obs, task, key, epsilon) -> action, by GPI over the task's skills


def make_optimizer(cfg: Config, params: dict) -> optax.GradientTransformation:
    adam = optax.adam(cfg.learning_rate)
    if cfg.train == "all":
        return adam
    trained = {"w"} if cfg.train == "w" else {"w", "psi_new"}
    labels = {k: jax.tree.map(lambda _, k=k: "train" if k in trained else "frozen", v) for k, v in params.items()}
    return optax.multi_transform({"train": adam, "frozen": optax.set_to_zero()}, labels)


def identity_mask(n: int) -> jax.Array:
    return jnp.eye(n, dtype=bool)


def make_train(cfg: Config, library: tasks_lib.Task, family: tasks_lib.Task, skill_mask: jax.Array) -> Phase:
    """library: the skills' tasks (reward features come from them); family: the tasks acted on;
    skill_mask: (num_tasks, num_skills [+ num_tasks when fine-tuning]), which skills each task's
    policy may use."""
    num_skills, num_tasks = tasks_lib.num_tasks(library), tasks_lib.num_tasks(family)
    heads = num_skills + (num_tasks if cfg.train == "finetune" else 0)
    if skill_mask.shape != (num_tasks, heads):
        raise ValueError(f"skill_mask has shape {skill_mask.shape}, expected {(num_tasks, heads)}")
    task_at = lambda i: jax.tree.map(lambda x: x[i], family)

    def policy_action(params, obs, task, key, epsilon):
        k_eps, k_rand = jax.random.split(key)
        psi = networks.successor_features(params, cfg, num_skills, obs)
        greedy = jnp.argmax(networks.gpi_values(psi, params["w"][task], skill_mask[task]))
        explore = jax.random.uniform(k_eps) < epsilon
        return jnp.where(explore, jax.random.randint(k_rand, (), 0, reacher.NUM_ACTIONS), greedy)

    def init(key: jax.Array, params: dict | None = None) -> TrainState:
        k_params, k_env, k_state = jax.random.split(key, 3)
        if params is None:
            params = networks.init_params(k_params, cfg, num_skills, num_tasks)
        optimizer = make_optimizer(cfg, params)
        return TrainState(
            params=params,
            target_params=params,
            opt_state=optimizer.init(params),
            buffer=buffer_lib.init(cfg.buffer_size, reacher.OBS_DIM),
            env=reacher.reset(k_env),  # replaced at the first episode start
            task=jnp.zeros((), jnp.int32),
            key=k_state,
            step=jnp.zeros((), jnp.int32),
        )

    def train_step(ts: TrainState, weights: LossWeights):
        key, k_act, k_sample = jax.random.split(ts.key, 3)
        warmup = ts.step < cfg.learning_starts  # act uniformly and do not learn yet
        action = policy_action(ts.params, ts.env.obs, ts.task, k_act, jnp.where(warmup, 1.0, cfg.epsilon))
        env = reacher.step(ts.env, action)
        reward = tasks_lib.reward(task_at(ts.task), env.obs)
        buf = buffer_lib.add(ts.buffer, buffer_lib.Transition(ts.env.obs, action, env.obs, ts.task, reward))
        batch = buffer_lib.sample(buf, k_sample, cfg.batch_size)
        grads, parts = jax.grad(losses.total_loss, has_aux=True)(
            ts.params, ts.target_params, batch, cfg, weights, library
        )
        optimizer = make_optimizer(cfg, ts.params)
        updates, opt_state = optimizer.update(grads, ts.opt_state, ts.params)
        params = optax.apply_updates(ts.params, updates)
        keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(warmup, o, n), new, old)
        ts = ts.replace(
            params=keep(params, ts.params), opt_state=keep(opt_state, ts.opt_state),
            buffer=buf, env=env, key=key, step=ts.step + 1,
        )
        return ts, (reward, parts)

    def episode(ts: TrainState, weights: LossWeights):
        key, k_reset, k_task = jax.random.split(ts.key, 3)
        copy = ts.step % cfg.target_period == 0
        target = jax.tree.map(lambda p, t: jnp.where(copy, p, t), ts.params, ts.target_params)
        ts = ts.replace(
            env=reacher.reset(k_reset), task=jax.random.randint(k_task, (), 0, num_tasks),
            target_params=target, key=key,
        )
        task = ts.task
        ts, (rewards, parts) = jax.lax.scan(lambda s, _: train_step(s, weights), ts, None, T)
        return ts, (rewards.sum(), task, parts.mean(0))

    def evaluate(params: dict, key: jax.Array) -> jax.Array:
        """Mean return per task over cfg.eval_episodes episodes: (2, num_tasks), greedy then random."""

        def run(key, task, epsilon):
            k_reset, k_steps = jax.random.split(key)

            def body(carry, _):
                env, key = carry
                key, k_act = jax.random.split(key)
                env = reacher.step(env, policy_action(params, env.obs, task, k_act, epsilon))
                return (env, key), tasks_lib.reward(task_at(task), env.obs)

            _, rewards = jax.lax.scan(body, (reacher.reset(k_reset), k_steps), None, T)
            return rewards.sum()

        eps = jnp.array([0.0, 1.0])
        keys = jax.random.split(key, (2, num_tasks, cfg.eval_episodes))
        task_ids = jnp.broadcast_to(jnp.arange(num_tasks)[None, :, None], keys.shape[:3])
        eps_b = jnp.broadcast_to(eps[:, None, None], keys.shape[:3])
        flat = lambda x: x.reshape(-1, *x.shape[3:])
        returns = jax.vmap(run)(flat(keys), flat(task_ids), flat(eps_b))
        return returns.reshape(2, num_tasks, cfg.eval_episodes).mean(-1)

    def run_chunk(ts: TrainState, weights: LossWeights):
        ts, (returns, task_ids, parts) = jax.lax.scan(
            lambda s, _: episode(s, weights), ts, None, cfg.eval_every // T
        )
        key, k_eval = jax.random.split(ts.key)
        ts = ts.replace(key=key)
        return ts, ChunkMetrics(returns, task_ids, parts, evaluate(ts.params, k_eval))

    return Phase(init=init, run_chunk=run_chunk, evaluate=evaluate, act=policy_action)
