"""What a transfer measures once it has trained, every agent in one compiled program whose
episodes step in lockstep (one batched env step for all, ``rollout.lockstep``):
- both reward-prediction errors of each GPI and fine-tuned agent: the NMSE of phi^T w' on held-out
  random-policy transitions, and on fresh greedy episodes of its own policy for each task;
- the best single library skill on each new task, chosen by its true return (an oracle selection):
  the number that frames a GPI transfer. GPI may beat it by switching skills within an episode,
  or fall short of it where phi^T w' misjudges the skills' values.
Agents whose arm is data (a sweep's arms: ``Batch.dynamics``) are measured in their own arm, the
held-out episodes too.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.learning.agent import Agent, make_agent, skill_mask
from sfjax.learning.buffer import Transition
from sfjax.loop import rollout, seeding
from sfjax.loop.compiled import over_agents, stack_variants
from sfjax.loop.compile_time import RUN_ONCE
from sfjax.storage.metrics import Measured
from sfjax.storage.stored import Library

HELD_OUT_EPISODES = 10  # random-policy episodes for the off-policy NMSE
ON_POLICY_EPISODES = 4  # greedy episodes per task for the on-policy NMSE
SKILL_EPISODES = 4  # greedy episodes of each library skill, as many as an evaluation runs


class Kind(NamedTuple):
    """What a batch's program folds in: its agent (a value), acting by the skills of ``mask``
    (``learning.agent.MASKS``)."""

    agent: Agent
    mask: str


@dataclasses.dataclass
class Batch:
    """Agents of one kind, measured together over (variants, seeds): ``params`` have leading axes
    (variants, seeds), ``families`` (variants,): the tasks each variant's rewards are measured on."""

    agents: list[config.AgentId]
    kind: Kind
    params: dict
    families: tasks_lib.Task
    dynamics: Any = None  # each variant's env dynamics (leading axis variants), or None: the env's


def prediction_error(agent: Agent, params: dict, family: tasks_lib.Task, batch: Transition) -> jax.Array:
    """Normalised squared error of phi^T w' against each task's reward, per task: (num_tasks,).

    1 means no better than predicting the mean reward; 0 is a perfect fit.
    """
    pred = agent.transition_features(params, batch) @ params["w"].T  # (n, num_tasks)
    true = jax.vmap(lambda o: tasks_lib.rewards(family, o, agent.env))(batch.next_obs)
    return jnp.mean((pred - true) ** 2, 0) / jnp.maximum(jnp.var(true, 0), 1e-8)


def _own_episodes(b: Kind, params: dict, keys: jax.Array):
    """Greedy episodes of each agent's policy for each of its tasks: (episode keys (variants,
    seeds, tasks, episodes), policy, record), the keys as transfer measured them alone."""
    per_task = jax.vmap(lambda k: jax.vmap(lambda k: jax.random.split(k, ON_POLICY_EPISODES))(
        jax.random.split(k, b.agent.num_tasks)))(keys)
    mask = skill_mask(b.agent, b.mask)
    act = lambda p, obs, k: jax.vmap(lambda task, obs, k: jax.vmap(b.agent.policy(p, mask, task, 0.0))(obs, k))(
        jnp.arange(b.agent.num_tasks), obs, k)
    lead = jax.tree.leaves(params)[0].shape[:2]
    return (jnp.broadcast_to(per_task, (*lead, *per_task.shape[1:])), lambda obs, k: over_agents(act)(params, obs, k),
            rollout.step_transition)


def _skill_episodes(b: Kind, params: dict, families: tasks_lib.Task, keys: jax.Array):
    """Greedy episodes of each library skill for its own library task, recording the rewards of
    every task of the variant's family: (episode keys (variants, seeds, skills, episodes), policy, record)."""
    n = b.agent.num_skills
    per_skill = jax.vmap(lambda k: jax.random.split(k, (n, SKILL_EPISODES)))(keys)
    own = jnp.broadcast_to(jnp.arange(n)[:, None], (n, SKILL_EPISODES))
    mask = skill_mask(b.agent, b.mask)
    act = lambda p, obs, k: jax.vmap(jax.vmap(lambda j, obs, k: b.agent.policy(p, mask, j, 0.0)(obs, k)))(own, obs, k)
    rewards = lambda family, next_obs: jax.vmap(jax.vmap(jax.vmap(lambda o: tasks_lib.rewards(family, o, b.agent.env))))(next_obs)
    lead = jax.tree.leaves(params)[0].shape[:2]
    return (jnp.broadcast_to(per_skill, (*lead, *per_skill.shape[1:])), lambda obs, k: over_agents(act)(params, obs, k),
            lambda obs, action, next_obs: jax.vmap(rewards)(families, next_obs))


@functools.partial(jax.jit, static_argnums=(0, 1), compiler_options=RUN_ONCE)
def program(errors: tuple[Kind, ...], skills: tuple[Kind, ...], e_params, e_families, s_params, s_families, keys,
            e_dynamics=None, s_dynamics=None):
    """The measurements of every errors and skills batch of these kinds, from their params,
    families and dynamics (None: the env's) and the keys of ``measure_keys``: ([(NMSE held out,
    NMSE on policy), both (variants, seeds, num_tasks)] per errors batch, [returns (variants, seeds,
    num_skills, num_tasks)] per skills batch). Every batch's agent acts in one env; the held-out
    episodes are shared, or, for a batch with dynamics, its own from the same keys in each
    variant's dynamics."""
    env = (list(errors) + list(skills))[0].agent.env
    e_dynamics, s_dynamics = e_dynamics or (None,) * len(errors), s_dynamics or (None,) * len(skills)
    batches = [(*_own_episodes(b, p, keys["on_policy"]), d) for b, p, d in zip(errors, e_params, e_dynamics)]
    batches += [(*_skill_episodes(b, p, f, keys["skills"]), d) for b, p, f, d in zip(skills, s_params, s_families, s_dynamics)]
    held_keys = jax.random.split(keys["held_out"], HELD_OUT_EPISODES)
    own_held = [d is not None for d in e_dynamics]  # as rollout.random_transitions's, in each variant's arm
    for d in e_dynamics:
        if d is not None:
            n = jax.tree.leaves(d)[0].shape[0]
            batches.append((jnp.broadcast_to(held_keys, (n, *held_keys.shape)),
                            jax.vmap(jax.vmap(rollout.random_policy(env))), rollout.step_transition, d))
    if errors and not all(own_held):  # the shared held-out transitions
        batches.append((held_keys, jax.vmap(rollout.random_policy(env)), rollout.step_transition, None))
    out = rollout.lockstep(env, *zip(*[(k, policy) for k, policy, *_ in batches]), env.episode_length,
                           [record for _, _, record, _ in batches],
                           [rollout.per_episode(d, 1, k.shape) for k, _, _, d in batches])
    held = iter(out[len(errors) + len(skills):])
    held_out = [rollout.as_transitions(*next(held)) if mine else None for mine in own_held]
    shared = rollout.as_transitions(*out[-1]) if errors and not all(own_held) else None

    def nmse(agent, params, family, own, held_out):
        on_policy = jax.vmap(lambda batch: prediction_error(agent, params, family, batch))(own)
        return prediction_error(agent, params, family, held_out), jnp.diagonal(on_policy)

    measured = [jax.vmap(jax.vmap(functools.partial(nmse, b.agent), in_axes=(0, None, 0, None)),
                         in_axes=(0, 0, 0, None if h is None else 0))(p, f, rollout.as_transitions(*own), shared if h is None else h)
                for b, p, f, own, h in zip(errors, e_params, e_families, out, held_out)]
    returns = [r.sum(0).mean(3) for r in out[len(errors):len(errors) + len(skills)]]  # (T, V, S, skills, E, tasks)
    return measured, returns


def measure_keys(first_seed: int, seeds: int) -> dict:
    """The program's keys: the held-out episodes' one key, the others split per seed (a seed's
    key does not depend on how many seeds run)."""
    return {"held_out": jax.random.key(seeding.HELD_OUT), "on_policy": seeding.seed_keys(seeding.ON_POLICY, first_seed, seeds),
            "skills": seeding.seed_keys(seeding.SKILLS, first_seed, seeds)}


def error_batches(groups, stacked: Sequence[dict]) -> list[Batch]:
    """The GPI and fine-tuned groups of a transfer program (``sfjax.loop.compiled.Group``; the learner from
    scratch, started fresh, has no w' on library features to measure), with each group's trained
    params as the program held them (``sfjax.loop.driver.Trained.stacked``)."""
    return [Batch(g.agents, Kind(g.phase.agent, g.phase.mask), params, g.families, g.dynamics)
            for g, params in zip(groups, stacked) if g.params is not None]


def skill_batches(transfers: Sequence[tuple[str, Library, tasks_lib.Task]], dynamics: Sequence | None = None) -> list[Batch]:
    """Every library skill of each (run, library, family) on that family, measured for the run's
    GPI agents, in that transfer's ``dynamics`` where given (None: the env's): one batch per library
    and config, its variants the config's agents on each family of one shape."""
    dynamics = dynamics or [None] * len(transfers)
    by_kind: dict = {}
    for (run, library, family), arm in zip(transfers, dynamics):
        for agent, cfg in library.configs.items():
            key = (id(library), config.program_config(cfg), tasks_lib.shape(family))
            by_kind.setdefault(key, []).append((config.AgentId(agent, "gpi", run), library, agent, family, arm))
    batches = []
    for (_, cfg, _), entries in by_kind.items():
        library = entries[0][1]
        agent = make_agent(cfg, library.env, library.tasks, tasks_lib.num_tasks(library.tasks))
        arms = [arm for *_, arm in entries]
        batches.append(Batch([name for name, *_ in entries], Kind(agent, "own"),
                             stack_variants([library.params[a] for _, _, a, _, _ in entries]),
                             stack_variants([f for _, _, _, f, _ in entries]), None if arms[0] is None else stack_variants(arms)))
    return batches


def program_inputs(errors: Sequence[Batch], skills: Sequence[Batch], first_seed: int, seeds: int) -> tuple:
    return ([b.params for b in errors], [b.families for b in errors], [b.params for b in skills],
            [b.families for b in skills], measure_keys(first_seed, seeds), tuple(b.dynamics for b in errors),
            tuple(b.dynamics for b in skills))


def measure(errors: Sequence[Batch], skills: Sequence[Batch], first_seed: int, seeds: int) -> dict[config.AgentId, Measured]:
    """In one program, every errors batch's agents' reward-prediction NMSEs (seeds, num_tasks), and
    every skills batch's agents' skill returns (seeds, num_skills, num_tasks) with the best skill's
    return on each task (seeds, num_tasks); by agent."""
    kinds = lambda batches: tuple(b.kind for b in batches)
    measured, returns = jax.device_get(program(kinds(errors), kinds(skills), *program_inputs(errors, skills, first_seed, seeds)))
    fields: dict = {}
    for b, (off, on) in zip(errors, measured):
        for v, agent in enumerate(b.agents):
            fields.setdefault(agent, {}).update(reward_prediction_nmse=off[v], reward_prediction_nmse_on_policy=on[v])
    for b, per_skill in zip(skills, returns):
        for v, agent in enumerate(b.agents):
            fields.setdefault(agent, {}).update(skill_returns=per_skill[v], best_skill_return=per_skill[v].max(1))
    return {agent: Measured(**f) for agent, f in fields.items()}


def constant_action_returns(env, family: tasks_lib.Task, seeds: int, episodes: int = SKILL_EPISODES) -> dict:
    """A reference for a family of tasks: every constant action's return on each task (episodes
    from seeds * episodes random resets), and the best constant action per task (an oracle of
    env.num_actions fixed policies, chosen by true return). Keys: "per_action" (actions, tasks),
    "best_action" and "best" (tasks,), "mean" (the best, averaged over tasks)."""
    keys = seeding.seed_keys(seeding.CONSTANT, 0, seeds * episodes)

    def episode_return(action, key):
        _, _, next_obs = rollout.rollout(env, key, lambda obs, k: action, env.episode_length)
        return jax.vmap(lambda o: tasks_lib.rewards(family, o, env))(next_obs).sum(0)

    per_action = jax.jit(jax.vmap(lambda a: jax.vmap(lambda k: episode_return(a, k))(keys).mean(0)),
                         compiler_options=RUN_ONCE)(jnp.arange(env.num_actions))
    per_action = jax.device_get(per_action)
    best = per_action.max(0)
    return {"per_action": per_action.tolist(), "best_action": per_action.argmax(0).tolist(), "best": best.tolist(),
            "mean": float(best.mean()), "episodes": seeds * episodes}
