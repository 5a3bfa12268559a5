"""Plots that need no explaining: one colour per agent everywhere, legends off the curves."""

import numpy as np

from sfjax.config import AgentId
from sfjax.storage import metrics
from sfjax.envs import reacher
from sfjax.views import figures, plots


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


def figure_data(d: int, rng) -> tuple[dict, dict]:
    """Figures 5 and 6's data of both agents at feature dimension d, as figures.json holds it."""
    data, over_seeds = {}, {}
    for agent in figures.AGENTS:
        data[agent] = {
            "sweep": [{"variable": name, "values": np.linspace(-1, 1, 11), "phi_mean_over_actions": rng.uniform(-1, 1, (11, d))}
                      for name in reacher.ENV.state_names],
            "task_vector": rng.normal(size=d), "speed_task": [1.0, 1.0],
            "trajectory_reward_pred": rng.normal(size=100), "trajectory_reward_true": rng.normal(size=100),
            "action_distance": rng.uniform(0, 1, (9, 9)), "most_distant_pair": (2, 6), "distance_states": 100,
            "phi_s0_of_pair": rng.uniform(-1, 1, (2, d))}
        over_seeds[agent] = {"mean_abs": {"largest_per_seed": [0.3, 0.4], "largest_mean": 0.35, "largest_ci95": 0.1,
                                          "most_distant_pairs": {"a2/a6": 2}}}
    return data, over_seeds


def test_figures_5_and_6_name_every_feature_at_d_8_and_stay_readable_at_d_32(monkeypatch, tmp_path):
    drawn = []
    monkeypatch.setattr(plots, "save", lambda fig, path, dpi: drawn.append(fig))
    rng = np.random.default_rng(0)
    for d in (8, 32):
        data, over_seeds = figure_data(d, rng)
        figures.plot_figure5(data, tmp_path / "5.png", d)
        figures.plot_figure6(data, over_seeds, tmp_path / "6.png", reacher.ENV.actions, d, "mean_abs")
    (five_8, six_8, five_32, six_32) = drawn
    assert [t.get_text() for t in five_8.legends[0].get_texts()] == [f"phi_{i}" for i in range(8)]
    assert not five_32.legends  # a colour scale of the 32 features, not 32 names
    bar_labels = lambda fig: [[t.get_text() for t in ax.get_xticklabels()] for ax in fig.axes
                              if any(t.get_text().startswith("phi_") for t in ax.get_xticklabels())]
    assert all(labels == [f"phi_{i}" for i in range(8)] for labels in bar_labels(five_8) + bar_labels(six_8))
    for labels in bar_labels(five_32) + bar_labels(six_32):  # every 4th feature named, no two labels overlapping
        assert labels == [f"phi_{i}" for i in range(0, 32, 4)]
    assert len(bar_labels(five_32)) == 2 and len(bar_labels(six_32)) == 2  # each agent's w' and phi(s0, a) panels
