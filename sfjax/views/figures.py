"""The paper's Figures 5 and 6 drawn from what ``sfjax.phases.figures`` computed (figures.json's
data): Figure 5, the learnt features along each swept state variable, the speed task's w' and
phi^T w' against the true reward on a greedy episode; Figure 6, the action-feature distances.
"""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sfjax.views import plots  # noqa: E402

AGENTS = {"representation": "with auxiliary tasks", "no-aux": "without auxiliary tasks"}  # the agents drawn, as titled
NAMED_FEATURES = 10  # up to this many features, each has a colour of its own and a name in a legend


def feature_colors(d: int) -> list:
    """A colour a feature: matplotlib's ten up to NAMED_FEATURES, else a viridis ramp (none twice)."""
    return [f"C{i}" for i in range(d)] if d <= NAMED_FEATURES else list(plt.cm.viridis(np.linspace(0, 1, d)))


def feature_ticks(ax, d: int) -> None:
    """phi_i under every feature's bar up to NAMED_FEATURES, else under every ceil(d / 8)-th."""
    ticks = np.arange(0, d, 1 if d <= NAMED_FEATURES else -(-d // 8))
    ax.set_xticks(ticks, [f"phi_{i}" for i in ticks], fontsize=8)


def plot_figure5(data: dict[str, dict], path: pathlib.Path, d: int) -> None:
    agents = list(data)
    colors = feature_colors(d)
    fig = plt.figure(figsize=(6 * len(agents) + 1.5, 13), layout="constrained")
    grid = fig.add_gridspec(4, 2 * len(agents), height_ratios=[1, 1, 0.9, 0.9])
    for c, agent in enumerate(agents):
        data_c = data[agent]
        for v, sweep in enumerate(data_c["sweep"]):
            ax = fig.add_subplot(grid[v // 2, 2 * c + v % 2])
            phi = np.asarray(sweep["phi_mean_over_actions"])
            lines = [ax.plot(sweep["values"], phi[:, i], color=colors[i], linewidth=1)[0] for i in range(phi.shape[1])]
            ax.set_xlabel(f"{sweep['variable']} (others at s0 = 0)", fontsize=8)
            ax.set_ylabel("phi_i(s), mean over actions", fontsize=8)
            ax.set_ylim(-1.05, 1.05)
            if v == 0:
                ax.set_title(f"{agent} ({AGENTS.get(agent, '')})", fontsize=10, loc="left")
        w = np.asarray(data_c["task_vector"])
        ax_w = fig.add_subplot(grid[2, 2 * c:2 * c + 2])
        ax_w.bar(np.arange(len(w)), w, color=colors[:len(w)])  # the colours of the lines above
        feature_ticks(ax_w, len(w))
        ax_w.set_ylabel("weight")
        ax_w.set_title(f"task vector w' of the speed task m = {tuple(data_c['speed_task'])} (least squares)", fontsize=9)
        ax_r = fig.add_subplot(grid[3, 2 * c:2 * c + 2])
        ax_r.plot(data_c["trajectory_reward_pred"], label="predicted phi^T w'")
        ax_r.plot(data_c["trajectory_reward_true"], label="true reward")
        ax_r.set_xlabel("step of a greedy GPI episode of that task")
        ax_r.set_ylabel("reward")
        ax_r.legend(fontsize=8, loc="best")
    if d <= NAMED_FEATURES:  # one legend for every sweep panel, off the curves
        fig.legend(lines, [f"phi_{i}" for i in range(len(lines))], loc="outside right upper", fontsize=9, title="feature")
    else:  # a legend of d entries would not fit: the colour ramp's scale instead
        ramp = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, d - 1))
        fig.colorbar(ramp, ax=fig.axes, shrink=0.4, location="right", label="feature i of phi_i")
    fig.suptitle(f"Figure 5: learnt features, speed task vector and reward prediction (d = {d}, one seed)")
    plots.save(fig, path, dpi=110)


def plot_figure6(data: dict[str, dict], over_seeds: dict[str, dict], path: pathlib.Path, actions: tuple, d: int,
                 main_reading: str) -> None:
    """Seed 0's distance matrix and its most distant pair's features per agent (the paper's rows),
    and below, the largest distance of every seed with its mean and 95% CI. ``actions``: each
    action's controls (``Env.actions``), for the labels."""
    label = lambda a: [int(c) for c in actions[a]] if actions else ""
    agents = list(data)
    fig, axes = plt.subplots(3, len(agents), figsize=(5.5 * len(agents), 13), squeeze=False, layout="constrained")
    vmax = max(np.max(data_a["action_distance"]) for data_a in data.values())
    top = max(max(r[main_reading]["largest_per_seed"]) for r in over_seeds.values())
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
        feature_ticks(axes[1, c], len(x))
        axes[1, c].set_ylim(-1.05, 1.05)
        axes[1, c].set_ylabel("phi(s0, a)")
        axes[1, c].set_title("phi(s0, a) at s0 = [0, 0, 0, 0] for the most distant pair", fontsize=9)
        axes[1, c].legend(fontsize=8, loc="best")
        summary = over_seeds[agent][main_reading]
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


def most_often(pairs: dict[str, int], seeds: int) -> str:
    """The action pairs most often the most distant, ties named together: "a2/a6 and a4/a8 (5 of 10 seeds each)"."""
    top = max(pairs.values())
    tied = [pair for pair, count in pairs.items() if count == top]
    return f"{' and '.join(tied)} ({top} of {seeds} seeds{' each' if len(tied) > 1 else ''})"
