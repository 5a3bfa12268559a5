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
import pathlib

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sfjax import config  # noqa: E402
from sfjax import tasks as tasks_lib  # noqa: E402
from sfjax.learning.agent import Agent, make_agent  # noqa: E402
from sfjax.loop import rollout, seeding  # noqa: E402
from sfjax.storage import layout, metrics  # noqa: E402
from sfjax.storage.stored import Library  # noqa: E402
from sfjax.views import plots  # noqa: E402

STATE_NAMES = ["theta1", "theta2", "dtheta1 / 10", "dtheta2 / 10"]
SWEEP_RANGES = [(-np.pi, np.pi), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0)]
S0 = np.zeros(len(SWEEP_RANGES), np.float32)
DISTANCE_EPISODES = 100  # 100 episodes x T = 10K states, as in the paper
SPEED_TASK = (1.0, 1.0)
AGENTS = {"representation": "with auxiliary tasks", "no-aux": "without auxiliary tasks"}


def sweep_states(var: int, n: int = 101) -> np.ndarray:
    """States equal to S0 except variable ``var``, swept over its range: (n, 4)."""
    states = np.tile(S0, (n, 1))
    states[:, var] = np.linspace(*SWEEP_RANGES[var], n)
    return states


@functools.partial(jax.jit, static_argnums=0)
def _features(agent: Agent, params: dict, states: jax.Array) -> jax.Array:
    return agent.features(params, states)


def feature_sweep(agent: Agent, params: dict, n: int = 101) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each state variable: (swept values, phi averaged over actions (n, d))."""
    states = np.stack([sweep_states(var, n) for var in range(len(S0))])  # one call for all four sweeps
    phi = np.asarray(_features(agent, params, jnp.asarray(states)).mean(axis=-2))
    return [(states[var, :, var], phi[var]) for var in range(len(S0))]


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


@functools.partial(jax.jit, static_argnums=0)
def action_distances(agent: Agent, params: dict, states: jax.Array) -> dict[str, jax.Array]:
    """Every reading for each seed: params and states (seeds, n, obs) with a leading seed axis."""
    return jax.vmap(lambda p, s: readings(agent.features(p, s)))(params, states)


def most_distant_pair(dist: np.ndarray) -> tuple[int, int]:
    i, j = np.unravel_index(np.argmax(np.triu(dist, 1)), dist.shape)
    return int(i), int(j)


@functools.partial(jax.jit, static_argnums=0)
def _regression_data(agent: Agent, params: dict, task: tasks_lib.Task, batch):
    """phi(s, a) of each transition and the task's true reward at s'."""
    return agent.transition_features(params, batch), jax.vmap(lambda o: tasks_lib.reward(task, o, agent.env))(batch.next_obs)


def fit_task_vector(agent: Agent, params: dict, task: tasks_lib.Task, batch) -> np.ndarray:
    phi, r = (np.asarray(x, np.float64) for x in _regression_data(agent, params, task, batch))
    return np.linalg.lstsq(phi, r, rcond=None)[0].astype(np.float32)


@functools.partial(jax.jit, static_argnums=0)
def greedy_episode(agent: Agent, params: dict, w: jax.Array, key: jax.Array):
    """(obs, action, next_obs) of one greedy GPI episode over every library skill for task vector w."""
    mask = jnp.ones(agent.num_skills, bool)
    policy = lambda obs, k: agent.gpi_action(params, obs, w, mask, k, 0.0)
    return rollout.rollout(agent.env, key, policy, agent.env.episode_length)


def seed_keys(first: int, seeds: int) -> tuple[jax.Array, jax.Array]:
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
        "sweep": [{"variable": STATE_NAMES[v], "values": x, "phi_mean_over_actions": f}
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
        "phi_s0_of_pair": np.asarray(_features(agent, params, jnp.asarray(S0)))[list(pair)],
    }


def plot_figure5(data: dict[str, dict], path: pathlib.Path, d: int) -> None:
    agents = list(data)
    fig = plt.figure(figsize=(6 * len(agents) + 1.5, 13), layout="constrained")
    grid = fig.add_gridspec(4, 2 * len(agents), height_ratios=[1, 1, 0.9, 0.9])
    for c, agent in enumerate(agents):
        data_c = data[agent]
        for v, sweep in enumerate(data_c["sweep"]):
            ax = fig.add_subplot(grid[v // 2, 2 * c + v % 2])
            lines = ax.plot(sweep["values"], sweep["phi_mean_over_actions"], linewidth=1)
            ax.set_xlabel(f"{sweep['variable']} (others at s0 = 0)", fontsize=8)
            ax.set_ylabel("phi_i(s), mean over actions", fontsize=8)
            ax.set_ylim(-1.05, 1.05)
            if v == 0:
                ax.set_title(f"{agent} ({AGENTS.get(agent, '')})", fontsize=10, loc="left")
        w = np.asarray(data_c["task_vector"])
        ax_w = fig.add_subplot(grid[2, 2 * c:2 * c + 2])
        ax_w.bar(np.arange(len(w)), w, color=[f"C{i % 10}" for i in range(len(w))])  # colours of the lines above
        ax_w.set_xticks(np.arange(len(w)), [f"phi_{i}" for i in range(len(w))], fontsize=8)
        ax_w.set_ylabel("weight")
        ax_w.set_title(f"task vector w' of the speed task m = {tuple(data_c['speed_task'])} (least squares)", fontsize=9)
        ax_r = fig.add_subplot(grid[3, 2 * c:2 * c + 2])
        ax_r.plot(data_c["trajectory_reward_pred"], label="predicted phi^T w'")
        ax_r.plot(data_c["trajectory_reward_true"], label="true reward")
        ax_r.set_xlabel("step of a greedy GPI episode of that task")
        ax_r.set_ylabel("reward")
        ax_r.legend(fontsize=8, loc="best")
    fig.legend(lines, [f"phi_{i}" for i in range(len(lines))], loc="outside right upper", fontsize=9,
               title="feature")  # one legend for every sweep panel, off the curves
    fig.suptitle(f"Figure 5: learnt features, speed task vector and reward prediction (d = {d}, one seed)")
    plots.save(fig, path, dpi=110)


def plot_figure6(data: dict[str, dict], over_seeds: dict[str, dict], path: pathlib.Path, actions: tuple, d: int) -> None:
    """Seed 0's distance matrix and its most distant pair's features per agent (the paper's rows),
    and below, the largest distance of every seed with its mean and 95% CI. ``actions``: each
    action's controls (``Env.actions``), for the labels."""
    label = lambda a: [int(c) for c in actions[a]] if actions else ""
    agents = list(data)
    fig, axes = plt.subplots(3, len(agents), figsize=(5.5 * len(agents), 13), squeeze=False, layout="constrained")
    vmax = max(np.max(data_a["action_distance"]) for data_a in data.values())
    top = max(max(r[MAIN_READING]["largest_per_seed"]) for r in over_seeds.values())
    for c, agent in enumerate(agents):
        data_a = data[agent]
        i, j = data_a["most_distant_pair"]
        im = axes[0, c].imshow(data_a["action_distance"], vmin=0, vmax=vmax, cmap="viridis")
        axes[0, c].set_title(f"{agent}: mean |phi(s,a) - phi(s,a')| over {data_a['distance_states']} states\n"
                             f"largest: a{i} {label(i)} vs a{j} {label(j)} "
                             f"({data_a['action_distance'][i, j]:.3f})", fontsize=9)
        axes[0, c].set_xlabel("action a'")
        axes[0, c].set_ylabel("action a")
        fig.colorbar(im, ax=axes[0, c], fraction=0.046)
        phi = np.asarray(data_a["phi_s0_of_pair"])
        x = np.arange(phi.shape[1])
        axes[1, c].bar(x - 0.2, phi[0], 0.4, label=f"a{i}")
        axes[1, c].bar(x + 0.2, phi[1], 0.4, label=f"a{j}")
        axes[1, c].set_xticks(x, [f"phi_{k}" for k in x], fontsize=8)
        axes[1, c].set_ylim(-1.05, 1.05)
        axes[1, c].set_ylabel("phi(s0, a)")
        axes[1, c].set_title("phi(s0, a) at s0 = [0, 0, 0, 0] for the most distant pair", fontsize=9)
        axes[1, c].legend(fontsize=8, loc="best")
        summary = over_seeds[agent][MAIN_READING]
        per_seed = np.asarray(summary["largest_per_seed"])
        axes[2, c].plot(np.arange(len(per_seed)), per_seed, "o", color="C0", label="a seed")
        axes[2, c].axhline(summary["largest_mean"], color="C1", label="mean")
        axes[2, c].axhspan(summary["largest_mean"] - summary["largest_ci95"], summary["largest_mean"] + summary["largest_ci95"],
                           color="C1", alpha=0.2, label="95% CI")
        axes[2, c].set(xlabel="seed", ylabel="largest mean |phi(s,a) - phi(s,a')|", ylim=(0, 1.1 * top),
                       title=f"over {len(per_seed)} seeds: {summary['largest_mean']:.3f} ± {summary['largest_ci95']:.3f}; "
                             f"most often {most_often(summary['most_distant_pairs'], len(per_seed))}")
        axes[2, c].title.set_fontsize(9)
        axes[2, c].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"Figure 6: action-wise consistency of the learnt features (d = {d}; rows 1-2: seed 0)")
    plots.save(fig, path, dpi=110)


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


def most_often(pairs: dict[str, int], seeds: int) -> str:
    """The action pairs most often the most distant, ties named together: "a2/a6 and a4/a8 (5 of 10 seeds each)"."""
    top = max(pairs.values())
    tied = [pair for pair, count in pairs.items() if count == top]
    return f"{' and '.join(tied)} ({top} of {seeds} seeds{' each' if len(tied) > 1 else ''})"


def make_figures(library: Library, run: layout.Run, seed: int = 0,
                 distance_episodes: int = DISTANCE_EPISODES) -> dict:
    """Figures 5 and 6 for the agents of AGENTS found in the library; writes PNG and JSON (with
    every distance reading over all seeds under "over_seeds"). Every seed's random states come
    from one program, shared by the agents; seed s's are those it draws rolled out alone. The
    sweeps of Figure 5 are the Reacher's four state variables."""
    env = library.env
    if env.obs_dim != len(SWEEP_RANGES):
        raise ValueError(f"Figure 5 sweeps {len(SWEEP_RANGES)} state variables; the library's env has {env.obs_dim}")
    data_keys, traj_keys = seed_keys(library.first_seed, library.seeds)
    batches = jax.device_get(rollout.random_transitions(env, data_keys, distance_episodes))
    pick = lambda tree: jax.tree.map(lambda x: np.asarray(x)[seed], tree)  # in numpy: no op compiled per leaf
    agents = {}  # one Agent per config: agents of one config share the compiled functions
    data, over_seeds = {}, {}
    for name in AGENTS:
        if name in library.params:
            cfg = config.program_config(library.configs[name])
            if cfg not in agents:
                agents[cfg] = make_agent(cfg, env, library.tasks, tasks_lib.num_tasks(library.tasks))
            agent = agents[cfg]
            params = library.params[name]
            distances = jax.device_get(action_distances(agent, params, batches.obs))
            data[name] = figure_data(agent, pick(params), traj_keys[seed], pick(batches), pick(distances))
            over_seeds[name] = summarise_over_seeds(distances)
    run.figures.mkdir(parents=True, exist_ok=True)
    plot_figure5(data, run.figure(5), library.d)
    plot_figure6(data, over_seeds, run.figure(6), env.actions, library.d)
    metrics.write_json(run.figures_json, {"seed": seed, "library_d": library.d, "main_reading": MAIN_READING,
                                                  **data, "over_seeds": over_seeds})
    return data
