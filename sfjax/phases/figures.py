"""Interpretability figures (the paper's Figures 5 and 6) from a library of learnt features (the
paper draws d = 8; the protocol draws its d = 8 and d = 32 libraries).

Figure 5: the learnt features phi(s, .) (averaged over actions) as each state variable is swept
from s0 = [0, 0, 0, 0]; the task vector w' of the speed task m = (1, 1); and phi^T w' against
the true reward along a greedy GPI trajectory of that task.
Figure 6: mean |phi(s, a) - phi(s, a')| over states of random interaction, and phi(s0, a) for
the two most distant actions, and that largest distance over all of the library's seeds.
figures.json also holds two other readings of that distance (the Euclidean distance and the
largest per-feature difference, per state) and every reading's largest value and most distant
pair for each seed.

w' here is the least-squares fit of phi^T w' ~ r' on held-out random transitions: the best any
regression on these features can do, independent of a transfer run's optimiser.
One seed is drawn (``seed``, default 0), as the paper shows one.
"""

from __future__ import annotations

import collections
import functools

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.envs.base import Env
from sfjax.learning.agent import Agent, make_agent
from sfjax.loop import rollout, seeding
from sfjax.loop.compile_time import RUN_ONCE
from sfjax.storage import layout, metrics
from sfjax.storage.stored import Library
from sfjax.views.figures import AGENTS, plot_figure5, plot_figure6

DISTANCE_EPISODES = 100  # 100 episodes x T = 10K states, as in the paper
SPEED_TASK = (1.0, 1.0)


def sweep_states(env: Env, var: int, n: int = 101) -> np.ndarray:
    """States s0 = 0 but for variable ``var``, swept over its range (``Env.state_ranges``): (n, obs_dim)."""
    states = np.zeros((n, env.obs_dim), np.float32)
    states[:, var] = np.linspace(*env.state_ranges[var], n)
    return states


@functools.partial(jax.jit, static_argnums=0, compiler_options=RUN_ONCE)
def _features(agent: Agent, params: dict, states: jax.Array) -> jax.Array:
    return agent.features(params, states)


def feature_sweep(agent: Agent, params: dict, n: int = 101) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each state variable: (swept values, phi averaged over actions (n, d))."""
    env = agent.env
    states = np.stack([sweep_states(env, var, n) for var in range(env.obs_dim)])  # one call for every sweep
    phi = np.asarray(_features(agent, params, jnp.asarray(states)).mean(axis=-2))
    return [(states[var, :, var], phi[var]) for var in range(env.obs_dim)]


# Three readings of Section 5.5's "average difference between action features over 10K states",
# each a (K, K) matrix averaged over states, from diff = phi(s, a) - phi(s, a'): (n, K, K, d).
# MAIN_READING is the one Figure 6 draws; results/README.md says why.
READINGS = {
    "mean_abs": lambda diff: jnp.abs(diff).mean(axis=(0, 3)),  # mean over states and features of |diff|
    "euclidean": lambda diff: jnp.linalg.norm(diff, axis=-1).mean(0),  # ||diff||_2 per state
    "max_feature": lambda diff: jnp.abs(diff).max(-1).mean(0),  # largest feature's |diff| per state
}
MAIN_READING = "mean_abs"


def readings(phi: jax.Array) -> dict[str, jax.Array]:
    diff = phi[:, :, None] - phi[:, None, :]
    return {name: reading(diff) for name, reading in READINGS.items()}


@functools.partial(jax.jit, static_argnums=0, compiler_options=RUN_ONCE)
def action_distances(agent: Agent, params: dict, states: jax.Array) -> dict[str, jax.Array]:
    """Every reading for each seed: params and states (seeds, n, obs) with a leading seed axis."""
    return jax.vmap(lambda p, s: readings(agent.features(p, s)))(params, states)


def most_distant_pair(dist: np.ndarray) -> tuple[int, int]:
    i, j = np.unravel_index(np.argmax(np.triu(dist, 1)), dist.shape)
    return int(i), int(j)


@functools.partial(jax.jit, static_argnums=0, compiler_options=RUN_ONCE)
def _regression_data(agent: Agent, params: dict, task: tasks_lib.Task, batch):
    """phi(s, a) of each transition and the task's true reward at s'."""
    return agent.transition_features(params, batch), jax.vmap(lambda o: tasks_lib.reward(task, o, agent.env))(batch.next_obs)


def fit_task_vector(agent: Agent, params: dict, task: tasks_lib.Task, batch) -> np.ndarray:
    phi, r = (np.asarray(x, np.float64) for x in _regression_data(agent, params, task, batch))
    return np.linalg.lstsq(phi, r, rcond=None)[0].astype(np.float32)


@functools.partial(jax.jit, static_argnums=0, compiler_options=RUN_ONCE)
def greedy_episode(agent: Agent, params: dict, w: jax.Array, key: jax.Array):
    """(obs, action, next_obs) of one greedy GPI episode over every library skill for task vector w."""
    policy = agent.policy({**params, "w": w[None]}, jnp.ones((1, agent.num_skills), bool), 0, 0.0)
    return rollout.rollout(agent.env, key, policy, agent.env.episode_length)


def figure_keys(first: int, seeds: int) -> tuple[jax.Array, jax.Array]:
    """Each seed's two keys, for its random states and its greedy episode (``sfjax.loop.seeding``)."""
    return jax.vmap(lambda k: tuple(jax.random.split(k)))(seeding.seed_keys(seeding.FIGURES, first, seeds))


def figure_data(agent: Agent, params: dict, traj_key: jax.Array, batch, distances: dict[str, np.ndarray]) -> dict:
    """Everything Figures 5 and 6 show for one agent and seed, given its random transitions
    ``batch`` and their action distances (every reading's (K, K) matrix)."""
    task = tasks_lib.speed_task(*SPEED_TASK)
    w = fit_task_vector(agent, params, task, batch)
    obs, actions, next_obs = greedy_episode(agent, params, jnp.asarray(w), traj_key)
    traj = batch.replace(obs=obs, action=actions.astype(jnp.int32), next_obs=next_obs)
    phi_traj, reward_traj = map(np.asarray, _regression_data(agent, params, task, traj))
    dist = distances[MAIN_READING]
    pair = most_distant_pair(dist)
    return {
        "sweep": [{"variable": agent.env.state_names[v], "values": x, "phi_mean_over_actions": f}
                  for v, (x, f) in enumerate(feature_sweep(agent, params))],
        "speed_task": list(SPEED_TASK),
        "task_vector": w,
        "trajectory_reward_true": reward_traj,
        "trajectory_reward_pred": phi_traj @ w,
        "distance_states": int(batch.obs.shape[0]),
        "action_distance": dist,
        "most_distant_pair": pair,
        "action_distances": distances,
        "most_distant_pairs": {name: most_distant_pair(m) for name, m in distances.items()},
        "phi_s0_of_pair": np.asarray(_features(agent, params, jnp.zeros(agent.env.obs_dim)))[list(pair)],
    }


def summarise_over_seeds(distances: dict[str, np.ndarray]) -> dict:
    """For each reading, given as (seeds, K, K): the largest action-feature distance over seeds
    (mean and 95% CI, and each seed's) and how often each action pair is the most distant (and
    which it is for each seed)."""
    summary = {}
    for reading, per_seed in distances.items():
        pairs = [most_distant_pair(dist) for dist in per_seed]
        largest = [float(dist[i, j]) for dist, (i, j) in zip(per_seed, pairs)]
        names = [f"a{i}/a{j}" for i, j in pairs]
        mean, half = metrics.mean_ci(np.asarray(largest))
        summary[reading] = {"largest_mean": float(mean), "largest_ci95": float(half), "seeds": len(per_seed),
                            "most_distant_pairs": dict(collections.Counter(names).most_common()),
                            "largest_per_seed": largest, "pair_per_seed": names}
    return summary


def make_figures(library: Library, run: layout.Run, seed: int = 0,
                 distance_episodes: int = DISTANCE_EPISODES) -> dict:
    """Figures 5 and 6 for the agents of AGENTS found in the library; writes PNG and JSON (with
    every distance reading over all seeds under "over_seeds"). Every seed's random states come
    from one program, shared by the agents; seed s's are those it draws rolled out alone. Figure 5
    sweeps each of the env's state variables over its range (``Env.state_ranges``)."""
    env = library.env
    if not len(env.state_names) == len(env.state_ranges) == env.obs_dim:
        raise ValueError(f"Figure 5 sweeps each of the env's {env.obs_dim} state variables: its env value needs "
                         "state_names and state_ranges, one a variable")
    data_keys, traj_keys = figure_keys(library.first_seed, library.seeds)
    batches = jax.device_get(rollout.random_transitions(env, data_keys, distance_episodes))
    pick = lambda tree: jax.tree.map(lambda x: np.asarray(x)[seed], tree)  # in numpy: no op compiled per leaf
    data, over_seeds = {}, {}
    for name in AGENTS:
        if name in library.params:
            # the config without its loss weights, which the figures do not read: agents of one such
            # config are one value, whose compiled functions jit's cache shares
            agent = make_agent(config.program_config(library.configs[name]), env, library.tasks,
                               tasks_lib.num_tasks(library.tasks))
            params = library.params[name]
            distances = jax.device_get(action_distances(agent, params, batches.obs))
            data[name] = figure_data(agent, pick(params), traj_keys[seed], pick(batches), pick(distances))
            over_seeds[name] = summarise_over_seeds(distances)
    run.figures.mkdir(parents=True, exist_ok=True)
    plot_figure5(data, run.figure(5), library.d)
    plot_figure6(data, over_seeds, run.figure(6), env.actions, library.d, MAIN_READING)
    metrics.write_json(run.figures_json, {"seed": seed, "library_d": library.d, "main_reading": MAIN_READING,
                                          **data, "over_seeds": over_seeds})
    return data
