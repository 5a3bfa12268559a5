"""The best single library skill on each new task, chosen by its true return (an oracle selection):
the number that frames a GPI transfer. GPI may beat it by switching skills within an episode, or
fall short of it where phi^T w' misjudges the skills' values.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import ahead, rollout
from sfjax import tasks as tasks_lib
from sfjax.agent import Agent, make_agent
from sfjax.checkpoints import Library
from sfjax.envs import reacher
from sfjax.train import identity_mask

EPISODES = 4  # greedy episodes of each skill, as many as an evaluation runs


def skill_returns(agent: Agent, episodes: int = EPISODES):
    """Compiled (library params, keys, family) -> (seeds, num_skills, num_tasks): the mean return on
    every task of ``family`` of each library skill acting greedily for its own library task."""
    own = identity_mask(agent.num_skills)

    def returns(params, key, family):
        def run(skill, key):
            reward = lambda obs, action, next_obs: tasks_lib.rewards(family, next_obs, agent.env)
            policy = agent.policy(params, own, skill, 0.0)
            return rollout.rollout(agent.env, key, policy, agent.env.episode_length, record=reward).sum(0)

        keys = jax.random.split(key, (agent.num_skills, episodes))
        skills = jnp.broadcast_to(jnp.arange(agent.num_skills)[:, None], keys.shape[:2])
        return jax.vmap(jax.vmap(run))(skills, keys).mean(1)

    return jax.jit(jax.vmap(returns, in_axes=(0, 0, None)))


def _keys(library: Library) -> jax.Array:
    return jax.random.split(jax.random.key(10_002), library.first_seed + library.seeds)[library.first_seed:]


def compiles(library: Library, family: tasks_lib.Task) -> list:
    """add_best_skill_returns' compiles from the library's shapes alone, as thunks that compile
    ahead of time (``sfjax.ahead``)."""
    jobs = []
    for cfg in set(library.configs.values()):
        agent = make_agent(cfg, reacher.ENV, library.tasks, tasks_lib.num_tasks(library.tasks))
        params = next(library.params[a] for a, c in library.configs.items() if c == cfg)
        jobs.append(lambda returns=skill_returns(agent), params=params: ahead.compile_ahead(returns, params, _keys(library), family))
    return jobs


def add_best_skill_returns(metrics_by_agent: dict, library: Library, family: tasks_lib.Task,
                           compiled: dict | None = None) -> None:
    """Into each library agent's metrics: "skill_returns" (seeds, skills, tasks) and
    "best_skill_return" (seeds, tasks), the best skill's return on each task. ``compiled``
    (config -> function), if given, is shared between calls."""
    keys = _keys(library)
    compiled = {} if compiled is None else compiled
    for agent, params in library.params.items():
        cfg = library.configs[agent]
        if cfg not in compiled:
            compiled[cfg] = skill_returns(make_agent(cfg, reacher.ENV, library.tasks, tasks_lib.num_tasks(library.tasks)))
        per_skill = np.asarray(ahead.run(compiled[cfg], params, keys, family))
        metrics_by_agent[agent]["skill_returns"] = per_skill
        metrics_by_agent[agent]["best_skill_return"] = per_skill.max(1)
