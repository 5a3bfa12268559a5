"""Figures like the paper's Figure 4: return against steps, mean and 95% CI over seeds."""

from __future__ import annotations

import io
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from sfjax import config  # noqa: E402
from sfjax.config import AgentId  # noqa: E402
from sfjax.storage import files  # noqa: E402
from sfjax.storage.metrics import AgentMetrics, mean_ci, smooth_episodes  # noqa: E402

EPISODES_PER_POINT = 10  # training curves average 10 episodes (1K steps) per point
# one colour per agent in every plot (a fine-tuned agent: its agent's, dotted); others take the rest
COLORS = {name: f"C{i}" for i, name in enumerate([*config.AGENTS, config.SCRATCH])}


def agent_color(agent: AgentId) -> str:
    base = config.SCRATCH if agent.role == "scratch" else agent.agent
    if base in COLORS:
        return COLORS[base]
    return f"C{len(COLORS) + sum(map(ord, base)) % (10 - len(COLORS))}"


def _band(ax, x, per_seed, label, **style):
    mean, half = mean_ci(per_seed, axis=0)
    (line,) = ax.plot(x, mean, label=label, **style)
    ax.fill_between(x, mean - half, mean + half, color=line.get_color(), alpha=0.2, linewidth=0)


def episode_length(m: AgentMetrics) -> int:
    """Steps per episode of a run's metrics: its steps (the last evaluation's) over its episodes."""
    return int(np.asarray(m.eval_steps)[-1]) // np.shape(m.episode_return)[-1]


def plot_curves(by_agent: dict[AgentId, AgentMetrics], title: str, path: pathlib.Path) -> None:
    """Left: returns of training episodes; right: greedy evaluation. Both averaged over tasks."""
    fig, (ax_train, ax_eval) = plt.subplots(1, 2, figsize=(13, 4), sharey=True, layout="constrained")
    random_ref, lengths = [], set()
    for agent, m in by_agent.items():
        style = {"color": agent_color(agent), "linestyle": ":" if agent.role == "finetuned" else "-"}
        length = episode_length(m)
        lengths.add(length)
        episodes = smooth_episodes(np.asarray(m.episode_return), EPISODES_PER_POINT)
        steps = (np.arange(episodes.shape[-1]) + 1) * EPISODES_PER_POINT * length
        _band(ax_train, steps, episodes, agent.name, **style)
        _band(ax_eval, np.asarray(m.eval_steps), np.asarray(m.eval_return).mean(-1), agent.name,
              marker="o", ms=3, **style)
        random_ref.append(np.asarray(m.random_return).mean())
    for ax in (ax_train, ax_eval):
        ax.axhline(np.mean(random_ref), color="grey", linestyle="--", label="random agent")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    ax_train.set_ylabel(f"return per episode (T = {', '.join(map(str, sorted(lengths)))})")
    ax_train.set_title("training episodes (epsilon-greedy)")
    ax_eval.set_title("greedy evaluation")
    fig.legend(*ax_eval.get_legend_handles_labels(), loc="outside right center", fontsize=8)  # off the curves
    n_seeds = next(iter(by_agent.values())).eval_return.shape[0] if by_agent else 0
    fig.suptitle(f"{title}: mean and 95% CI over {n_seeds} seeds, averaged over tasks")
    save(fig, path, dpi=120)


def plot_sweep(field: str, values: list, curves: dict, phases: list[str], path: pathlib.Path,
               averaged: str = "other swept fields averaged") -> None:
    """A sweep's final return against one field's values: a panel per phase (library, transfer),
    a line per agent with its 95% CI band over seeds. curves: (agent, phase) -> per value, the
    per-seed returns (seeds,); ``averaged`` says in the title what each point is over."""
    fig, axes = plt.subplots(1, len(phases), figsize=(max(5.5 * len(phases), 8), 4), squeeze=False, layout="constrained")
    numeric = all(isinstance(v, (int, float)) for v in values)
    positive = [v for v in values if numeric and v > 0]
    if positive and 0 in values and max(positive) / min(positive) >= 10:
        numeric = False  # decades and 0 (say lambda_aux 0, 0.1, 1): evenly spaced, as labels
    x = np.asarray(values, float) if numeric else np.arange(len(values))
    spare = iter(f"C{i}" for i in range(len(COLORS), 10))  # lines not named after an agent, in order
    colors = {agent: COLORS.get(agent) or next(spare, "black") for agent in dict.fromkeys(a for a, _ in curves)}
    for ax, what in zip(axes[0], phases):
        for (agent, phase), per_value in curves.items():
            if phase == what:
                _band(ax, x, np.stack(per_value, axis=1), agent, color=colors[agent], marker="o")
        if numeric and x.min() > 0 and x.max() / x.min() >= 10:
            ax.set_xscale("log")
        ax.set_xticks(x, [f"{v:g}" if isinstance(v, (int, float)) else str(v) for v in values])
        ax.set(xlabel=field, ylabel="final greedy return (mean over tasks)", title=what)
        ax.grid(alpha=0.3)
    fig.legend(*axes[0, -1].get_legend_handles_labels(), loc="outside right center", fontsize=8)  # off the lines
    n_seeds = len(next(iter(curves.values()))[0])
    fig.suptitle(f"Final return against {field}: mean and 95% CI over {n_seeds} seeds ({averaged})")
    save(fig, path, dpi=120)


def plot_heatmaps(first: tuple[str, list], second: tuple[str, list], means: dict, path: pathlib.Path) -> None:
    """A heat map of the final return (mean over seeds) per (agent, phase), over two swept fields."""
    (f1, v1), (f2, v2) = first, second
    fig, axes = plt.subplots(1, len(means), figsize=(4 * len(means), 3.6), squeeze=False, layout="constrained")
    for ax, ((agent, what), grid) in zip(axes[0], means.items()):
        image = ax.imshow(grid, cmap="viridis", aspect="auto")
        middle = (grid.min() + grid.max()) / 2
        for (i, j), value in np.ndenumerate(grid):  # dark text on the bright end of viridis
            ax.text(j, i, f"{value:.1f}", ha="center", va="center", color="black" if value > middle else "white", fontsize=8)
        ax.set_xticks(range(len(v2)), [f"{v:g}" for v in v2])
        ax.set_yticks(range(len(v1)), [f"{v:g}" for v in v1])
        ax.set(xlabel=f2, ylabel=f1, title=f"{agent}, {what}")
        fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle("Final greedy return, mean over seeds and tasks")
    save(fig, path, dpi=120)


def save(fig, path: pathlib.Path, dpi: int) -> None:
    """Write the figure whole or not at all (a failed write keeps the previous file), then close it."""
    rendered = io.BytesIO()
    fig.savefig(rendered, format="png", dpi=dpi)
    plt.close(fig)
    with files.replaced(path) as tmp:
        save_palette(Image.open(rendered), tmp)


def save_palette(image: Image.Image, path: pathlib.Path) -> None:
    """A PNG of 256 colours: a plot's lines, text and bands look the same at a third of the size."""
    image.convert("RGB").quantize(256).save(path, format="PNG", optimize=True)
