"""Interpretability figures (the paper's Figures 5 and 6) from d = 8 libraries.

Figure 5: the learnt features phi(s, .) (averaged over actions) as each state variable is swept
from s0 = [0, 0, 0, 0]; the task vector w' of the speed task m = (1, 1); and phi^T w' against
the true reward along a greedy GPI trajectory of that task.
Figure 6: mean |phi(s, a) - phi(s, a')| over states of random interaction, and phi(s0, a) for
the two most distant actions.

w' here is the least-squares fit of phi^T w' ~ r' on held-out random transitions: the best any
regression on these features can do, independent of a transfer run's optimiser.
One seed is shown (``seed``, default 0), as the paper shows one.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sfjax import config, losses, metrics, networks  # noqa: E402
from sfjax import tasks as tasks_lib  # noqa: E402
from sfjax.envs import reacher  # noqa: E402
from sfjax.transfer import random_transitions  # noqa: E402

STATE_NAMES = ["theta1", "theta2", "dtheta1 / 10", "dtheta2 / 10"]
SWEEP_RANGES = [(-np.pi, np.pi), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0)]
S0 = np.zeros(reacher.OBS_DIM, np.float32)
DISTANCE_EPISODES = 100  # 100 episodes x T = 10K states, as in the paper
SPEED_TASK = (1.0, 1.0)
AGENTS = {"representation": "with auxiliary tasks", "no-aux": "without auxiliary tasks"}


def sweep_states(var: int, n: int = 101) -> np.ndarray:
    """States equal to S0 except variable ``var``, swept over its range: (n, 4)."""
    states = np.tile(S0, (n, 1))
    states[:, var] = np.linspace(*SWEEP_RANGES[var], n)
    return states


def feature_sweep(params: dict, cfg: config.Config, n: int = 101) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each state variable: (swept values, phi averaged over actions (n, d))."""
    out = []
    for var in range(reacher.OBS_DIM):
        states = sweep_states(var, n)
        phi = networks.features(params, cfg, jnp.asarray(states)).mean(axis=-2)
        out.append((states[:, var], np.asarray(phi)))
    return out


def action_distance(params: dict, cfg: config.Config, states: jax.Array) -> np.ndarray:
    """(K, K) matrix of mean over states and features of |phi(s, a) - phi(s, a')|."""
    phi = networks.features(params, cfg, states)  # (n, K, d)
    return np.asarray(jnp.abs(phi[:, :, None] - phi[:, None, :]).mean(axis=(0, 3)))


def most_distant_pair(dist: np.ndarray) -> tuple[int, int]:
    i, j = np.unravel_index(np.argmax(np.triu(dist, 1)), dist.shape)
    return int(i), int(j)


def fit_task_vector(params, cfg, library, task: tasks_lib.Task, batch) -> np.ndarray:
    phi = np.asarray(losses.transition_features(params, cfg, library, batch), np.float64)
    r = np.asarray(jax.vmap(lambda o: tasks_lib.reward(task, o))(batch.next_obs), np.float64)
    return np.linalg.lstsq(phi, r, rcond=None)[0].astype(np.float32)


@functools.partial(jax.jit, static_argnames=("cfg", "num_skills"))
def greedy_trajectory(params, w: jax.Array, key: jax.Array, cfg: config.Config, num_skills: int):
    """Observations, actions and next observations of one greedy GPI episode for task vector w."""
    mask = jnp.ones(num_skills, bool)

    def body(env, _):
        psi = networks.successor_features(params, cfg, num_skills, env.obs)
        action = jnp.argmax(networks.gpi_values(psi, w, mask))
        nxt = reacher.step(env, action)
        return nxt, (env.obs, action, nxt.obs)

    _, out = jax.lax.scan(body, reacher.reset(key), None, reacher.EPISODE_LENGTH)
    return out


def figure_data(params: dict, cfg: config.Config, library: tasks_lib.Task, key: jax.Array,
                distance_episodes: int = DISTANCE_EPISODES) -> dict:
    """Everything Figures 5 and 6 show for one agent and seed."""
    k_data, k_traj = jax.random.split(key)
    batch = random_transitions(k_data, distance_episodes)
    task = tasks_lib.speed_task(*SPEED_TASK)
    w = fit_task_vector(params, cfg, library, task, batch)
    obs, actions, next_obs = greedy_trajectory(params, jnp.asarray(w), k_traj, cfg, tasks_lib.num_tasks(library))
    traj = batch.replace(obs=obs, action=actions.astype(jnp.int32), next_obs=next_obs)
    phi_traj = np.asarray(losses.transition_features(params, cfg, library, traj))
    dist = action_distance(params, cfg, batch.obs)
    pair = most_distant_pair(dist)
    return {
        "sweep": [{"variable": STATE_NAMES[v], "values": x, "phi_mean_over_actions": f}
                  for v, (x, f) in enumerate(feature_sweep(params, cfg))],
        "speed_task": list(SPEED_TASK),
        "task_vector": w,
        "trajectory_reward_true": np.asarray(jax.vmap(lambda o: tasks_lib.reward(task, o))(next_obs)),
        "trajectory_reward_pred": phi_traj @ w,
        "distance_states": int(batch.obs.shape[0]),
        "action_distance": dist,
        "most_distant_pair": pair,
        "phi_s0_of_pair": np.asarray(networks.features(params, cfg, jnp.asarray(S0)))[list(pair)],
    }


def plot_figure5(data: dict[str, dict], path: pathlib.Path) -> None:
    agents = list(data)
    fig = plt.figure(figsize=(6 * len(agents), 13))
    grid = fig.add_gridspec(4, 2 * len(agents), height_ratios=[1, 1, 0.9, 0.9])
    for c, agent in enumerate(agents):
        d = data[agent]
        for v, sweep in enumerate(d["sweep"]):
            ax = fig.add_subplot(grid[v // 2, 2 * c + v % 2])
            lines = ax.plot(sweep["values"], sweep["phi_mean_over_actions"], linewidth=1)
            ax.set_xlabel(f"{sweep['variable']} (others at s0 = 0)", fontsize=8)
            ax.set_ylim(-1.05, 1.05)
            if v == 0:
                ax.set_title(f"{agent} ({AGENTS.get(agent, '')}): phi(s, .), mean over actions", fontsize=9, loc="left")
                ax.legend(lines, [f"phi_{i}" for i in range(len(lines))], fontsize=6, ncol=2)
        w = np.asarray(d["task_vector"])
        ax_w = fig.add_subplot(grid[2, 2 * c:2 * c + 2])
        ax_w.bar(np.arange(len(w)), w, color=[f"C{i % 10}" for i in range(len(w))])  # colours of the lines above
        ax_w.set_xticks(np.arange(len(w)), [f"phi_{i}" for i in range(len(w))], fontsize=8)
        ax_w.set_ylabel("weight")
        ax_w.set_title(f"task vector w' of the speed task m = {tuple(d['speed_task'])} (least squares)", fontsize=9)
        ax_r = fig.add_subplot(grid[3, 2 * c:2 * c + 2])
        ax_r.plot(d["trajectory_reward_pred"], label="predicted phi^T w'")
        ax_r.plot(d["trajectory_reward_true"], label="true reward")
        ax_r.set_xlabel("step of a greedy GPI episode of that task")
        ax_r.set_ylabel("reward")
        ax_r.legend(fontsize=8)
    fig.suptitle("Figure 5: learnt features, speed task vector and reward prediction (d = 8, one seed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_figure6(data: dict[str, dict], path: pathlib.Path) -> None:
    agents = list(data)
    fig, axes = plt.subplots(2, len(agents), figsize=(5.5 * len(agents), 9), squeeze=False)
    vmax = max(np.max(d["action_distance"]) for d in data.values())
    for c, agent in enumerate(agents):
        d = data[agent]
        i, j = d["most_distant_pair"]
        im = axes[0, c].imshow(d["action_distance"], vmin=0, vmax=vmax, cmap="viridis")
        axes[0, c].set_title(f"{agent}: mean |phi(s,a) - phi(s,a')| over {d['distance_states']} states\n"
                             f"largest: a{i} {reacher.ACTIONS[i].astype(int).tolist()} vs "
                             f"a{j} {reacher.ACTIONS[j].astype(int).tolist()} "
                             f"({d['action_distance'][i, j]:.3f})", fontsize=9)
        axes[0, c].set_xlabel("action a'")
        axes[0, c].set_ylabel("action a")
        fig.colorbar(im, ax=axes[0, c], fraction=0.046)
        phi = np.asarray(d["phi_s0_of_pair"])
        x = np.arange(phi.shape[1])
        axes[1, c].bar(x - 0.2, phi[0], 0.4, label=f"a{i}")
        axes[1, c].bar(x + 0.2, phi[1], 0.4, label=f"a{j}")
        axes[1, c].set_xticks(x, [f"phi_{k}" for k in x], fontsize=8)
        axes[1, c].set_ylim(-1.05, 1.05)
        axes[1, c].set_title("phi(s0, a) at s0 = [0, 0, 0, 0] for the most distant pair", fontsize=9)
        axes[1, c].legend(fontsize=8)
    fig.suptitle("Figure 6: action-wise consistency of the learnt features (d = 8, one seed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_figures(lib_params: dict, meta: dict, out_dir: pathlib.Path, seed: int = 0,
                 distance_episodes: int = DISTANCE_EPISODES) -> dict:
    """Figures 5 and 6 for the agents of AGENTS found in the library; writes PNG and JSON."""
    from sfjax import checkpoints

    cfg = checkpoints.config_from_meta(meta)
    library = checkpoints.task_from_json(meta["tasks"])
    data = {}
    for agent in AGENTS:
        if agent in lib_params:
            p = jax.tree.map(lambda x: jnp.asarray(x[seed]), lib_params[agent])
            data[agent] = figure_data(p, dataclasses.replace(cfg, features="learnt"), library,
                                      jax.random.key(seed), distance_episodes)
    out_dir.mkdir(parents=True, exist_ok=True)
    plot_figure5(data, out_dir / "figure5.png")
    plot_figure6(data, out_dir / "figure6.png")
    metrics.write_json(out_dir / "figures.json", {"seed": seed, "library_d": cfg.d, **data})
    return data
