"""Plots that need no explaining: one colour per agent everywhere, legends off the curves."""

import numpy as np

from sfjax.config import AgentId
from sfjax.storage import metrics
from sfjax.views import plots


def agent_id(name: str) -> AgentId:
    """The transfer agent a legend's name names."""
    if name == "from scratch":
        return AgentId("representation", "scratch")
    return AgentId(name.removesuffix(" fine-tuned"), "finetuned" if name.endswith(" fine-tuned") else "gpi")


def curves(agents, seeds=2, evals=3):
    """Random metrics of the agents named (display names, as the legend shows them)."""
    rng = np.random.default_rng(0)
    return {agent_id(a): metrics.AgentMetrics(
        episode_return=rng.random((seeds, 40)), episode_task=np.zeros((seeds, 40), int), losses=np.zeros((seeds, 40, 3)),
        eval_return=rng.random((seeds, evals, 5)), random_return=rng.random((seeds, evals, 5)),
        eval_steps=np.arange(1, evals + 1) * 1000, timing=metrics.Timing(1.0, 1.0, 1.0)) for a in agents}


def drawn(by_agent, monkeypatch, tmp_path):
    """The figure plot_curves draws, before it is closed: {label: colour} of its lines, the figure."""
    import matplotlib.colors

    figs = []
    monkeypatch.setattr(plots, "save", lambda fig, path, dpi: figs.append(fig))
    plots.plot_curves(by_agent, "t", tmp_path / "x.png")
    fig = figs[0]
    lines = {line.get_label(): matplotlib.colors.to_hex(line.get_color()) for ax in fig.axes for line in ax.lines}
    return lines, fig


def test_an_agent_has_one_colour_in_every_plot(monkeypatch, tmp_path):
    library, _ = drawn(curves(["representation", "reward", "attached", "no-aux"]), monkeypatch, tmp_path)
    transfer, _ = drawn(curves(["no-aux", "from scratch", "representation", "representation fine-tuned"]),
                        monkeypatch, tmp_path)
    for agent in ("representation", "no-aux"):
        assert library[agent] == transfer[agent]
    assert transfer["representation fine-tuned"] == transfer["representation"]
    assert len({library[a] for a in library if a != "random agent"}) == 4


def test_the_legend_covers_no_curve(monkeypatch, tmp_path):
    lines, fig = drawn(curves(["representation", "reward", "from scratch"]), monkeypatch, tmp_path)
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    assert {t.get_text() for t in fig.legends[0].get_texts()} >= {"representation", "reward", "from scratch"}
    for ax in fig.axes:
        assert not legend.overlaps(ax.get_window_extent())
