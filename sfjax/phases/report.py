"""The paper's claims against a protocol's metrics: rows of (claim, paper, measured), Figure 4.

``claims(root)`` reads the run folders that the protocol under ``root`` recorded in its
protocol.json (each library's and transfer's metrics.json, each library's figures.json); a phase
not yet finished gives no rows.
``write_report`` writes REPORT.md and summary.json from them, with each phase's command, wall
time and compile time, the commit and the device.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from sfjax import config
from sfjax.config import AgentId
from sfjax.storage import files, layout, metrics
from sfjax.views import plots
from sfjax.views.figures import most_often

SCRATCH = AgentId("representation", "scratch")  # the learner from scratch
AGENTS = tuple(config.AGENTS)
PAPER_LIBRARY = {"representation": "~95, like reward", "reward": "~95", "attached": "clearly lower (fails)"}
PAPER_GOAL = {"representation": "~90, like reward", "reward": "~90"}
PAPER_SPEED = {"representation": "high (transfers)", "reward": "fails"}
PAPER_NMSE = {"reward": "large (cannot fit)", "representation": "small"}
PAPER_DISTANCE = {"representation": "0.3, actions 2 and 6", "no-aux": "0.15, actions 2 and 6"}
TITLES = {"library": "Skill library", "goal": "Goal transfer", "speed": "Speed transfer"}


def load_phase(folder: pathlib.Path) -> dict[AgentId, metrics.AgentMetrics]:
    """Every agent's metrics from a run folder's metrics.json, or {} where the folder has none."""
    found = layout.Run(folder).metrics
    return metrics.read_metrics(found) if found.is_file() else {}


def final(m: metrics.AgentMetrics) -> tuple[float, float]:
    """Final greedy return, averaged over tasks: mean and 95% CI half-width over seeds."""
    mean, half = metrics.mean_ci(m.final_return.mean(-1))
    return float(mean), float(half)


def plateau_step(m: metrics.AgentMetrics, tolerance: float = 1.0) -> int:
    """First evaluation step whose seed-mean return is within ``tolerance`` of the run's best."""
    curve = m.eval_return.mean(axis=(0, 2))
    return int(m.eval_steps[np.argmax(curve >= curve.max() - tolerance)])


def plateau_step_fraction(m: metrics.AgentMetrics, fraction: float) -> int:
    """First evaluation step whose seed-mean return has made ``fraction`` of the way from the
    random agent's return to the run's final one (0.8: the curve's knee)."""
    curve = m.eval_return.mean(axis=(0, 2))
    floor = m.random_return.mean()
    return int(m.eval_steps[np.argmax(curve - floor >= fraction * (curve[-1] - floor))])


def plateau_step_95(m: metrics.AgentMetrics) -> int:
    return plateau_step_fraction(m, 0.95)


def plateau_step_80(m: metrics.AgentMetrics) -> int:
    return plateau_step_fraction(m, 0.8)


RESAMPLES = 1000  # a reading's seed bootstrap


def seed_interval(m: metrics.AgentMetrics, reading) -> tuple[int, int]:
    """A reading's 95% interval over a bootstrap of the seeds (the same resamples for every reading):
    its ends are evaluation steps that resampled seeds' mean curves read, not interpolations."""
    seeds = np.asarray(m.eval_return).shape[0]
    picks = np.random.default_rng(0).integers(0, seeds, (RESAMPLES, seeds))
    got = [reading(dataclasses.replace(m, eval_return=m.eval_return[p], random_return=m.random_return[p])) for p in picks]
    low, high = np.percentile(got, [2.5, 97.5], method="inverted_cdf")
    return int(low), int(high)


def with_interval(m: metrics.AgentMetrics, reading) -> str:
    low, high = seed_interval(m, reading)
    return f"{reading(m)} [{low}-{high}]"


def plateaus(m: metrics.AgentMetrics) -> str:
    """Three readings of where a curve levels off, each with its seed-bootstrap 95% interval: its
    knee, 95% of the gain, and the best return's."""
    return (f"{with_interval(m, plateau_step_80)} (80% of the gain: the knee); {with_interval(m, plateau_step_95)} "
            f"(95%); {with_interval(m, plateau_step)} (within 1 of best)")


def fmt(pair, digits: int = 1) -> str:
    return f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"


def run_folders(root: pathlib.Path) -> list[tuple[int, str, pathlib.Path]]:
    """(d, kind, folder) of every phase the protocol under ``root`` finished, as its protocol.json
    records them: kind "library", "goal", "speed" or "figures"."""
    log = files.read_json(layout.Run(root).protocol_log)
    return [(d, kind, root / folder) for phase in log["phases"].values() for d, kind, folder in phase["folders"]]


def claims(root: pathlib.Path) -> list[tuple[str, str, str, str]]:
    """(key, claim, paper, measured) rows from the phases present under root."""
    rows = []
    folders = run_folders(root)
    found = {(d, kind): load_phase(folder) for d, kind, folder in folders if kind != "figures"}
    figures = {d: layout.Run(folder.parent).figures_json for d, kind, folder in folders if kind == "figures"}

    def claim(key, text, paper, ours):
        rows.append((key, text, paper, ours))

    steps_of = lambda run: f"{next(iter(run.values())).eval_steps[-1] // 1000}K" if run else ""
    for d in (32, 8):
        lib = found.get((d, "library"), {})
        for agent in (AgentId(a) for a in AGENTS if AgentId(a) in lib):
            claim(f"library_d{d}_{agent.name}", f"library return at {steps_of(lib)}, {agent.name} (d = {d})",
                  PAPER_LIBRARY.get(agent.name, "not shown"), fmt(final(lib[agent])))
        representation = lib.get(AgentId("representation"))
        if representation is not None:
            claim(f"random_library_d{d}", f"random agent, library goals (d = {d})", "not given",
                  f"{representation.random_return.mean():.1f}")
            claim(f"library_plateau_d{d}", f"library plateau step, representation (d = {d})", "~20K",
                  plateaus(representation))
        if AgentId("reward") in lib:
            claim(f"library_plateau_d{d}_reward", f"library plateau step, reward (d = {d})", "not given",
                  plateaus(lib[AgentId("reward")]))
        for family in ("goal", "speed"):
            run = found.get((d, family))
            if not run:
                continue
            paper = {"goal": PAPER_GOAL, "speed": PAPER_SPEED}[family]
            listed = [AgentId(a, "gpi") for a in AGENTS] + [SCRATCH] + [AgentId(a, "finetuned") for a in AGENTS]
            for agent in (a for a in listed if a in run):
                claim(f"{family}_d{d}_{agent.name}", f"{family} transfer return at {steps_of(run)}, {agent.name} (d = {d})",
                      paper.get(agent.name, "not shown"), fmt(final(run[agent])))
            for agent in (AgentId(a, "gpi") for a in AGENTS):
                if agent in run and run[agent].measured.best_skill_return is not None:
                    claim(f"{family}_d{d}_{agent.name}_best_skill", f"{family} tasks, best single library skill per task "
                          f"(oracle choice), {agent.name} (d = {d})", "not given",
                          fmt(metrics.mean_ci(run[agent].measured.best_skill_return.mean(-1))))
            claim(f"random_{family}_d{d}", f"random agent, {family} tasks (d = {d})",
                  "above the library's random agent" if family == "goal" else "not given",
                  f"{run[SCRATCH].random_return.mean():.1f}")
            for agent in (AgentId("representation", "gpi"), AgentId("reward", "gpi")):
                if family == "goal" and agent in run:
                    claim(f"goal_plateau_d{d}_{agent.name}", f"goal transfer plateau step, {agent.name} (d = {d})", "~2K",
                          plateaus(run[agent]))
            for agent, m in run.items():
                for key, policy in (("reward_prediction_nmse_on_policy", "on-policy"), ("reward_prediction_nmse", "random-policy")):
                    nmse = getattr(m.measured, key)
                    if family == "speed" and nmse is not None and agent.role != "finetuned":
                        claim(f"nmse_{policy}_speed_d{d}_{agent.name}", f"{policy} reward-prediction NMSE of phi^T w', "
                              f"speed tasks, {agent.name} (d = {d})", PAPER_NMSE.get(agent.name, "not given"),
                              fmt(metrics.mean_ci(nmse.mean(-1)), 3))
    for d in (8, 32):
        if d not in figures:
            continue
        figs = files.read_json(figures[d])
        for agent, paper in PAPER_DISTANCE.items():
            for reading, r in figs.get("over_seeds", {}).get(agent, {}).items():
                claim(f"distance_d{d}_{reading}_{agent}", f"largest action-feature distance, {agent}, {reading} "
                      f"(d = {d}, {r['seeds']} seeds)", paper if d == 8 else "not given",
                      f"{r['largest_mean']:.3f} ± {r['largest_ci95']:.3f}, most often "
                      f"{most_often(r['most_distant_pairs'], r['seeds'])}")
    return rows


def plot_figure4(root: pathlib.Path) -> None:
    """Figure 4's panels, one PNG per phase present: root/figure4_<run folder>.png."""
    for d, kind, folder in run_folders(root):
        by_agent = load_phase(folder) if kind != "figures" else {}
        if by_agent:
            plots.plot_curves(by_agent, f"{TITLES[kind]} (library d = {d})", layout.Run(root).plot(f"figure4_{folder.name}"))


def claims_table(rows) -> str:
    lines = ["| claim | paper | measured (mean ± 95% CI over seeds) |", "| --- | --- | --- |"]
    return "\n".join(lines + [f"| {text} | {paper} | {ours} |" for _, text, paper, ours in rows])


def write_summary(root: pathlib.Path) -> list[tuple[str, str, str, str]]:
    """Figure 4's panels and summary.json ({claim key: measured}) under root; returns the claims."""
    rows = claims(root)
    plot_figure4(root)
    files.write_json(layout.Run(root).summary, {key: ours for key, _, _, ours in rows})
    return rows


def write_report(root: pathlib.Path, phase_log: dict, header: str) -> str:
    """REPORT.md (the header, the phases' commands and timings, the claims), summary.json, Figure 4."""
    rows = write_summary(root)
    timing = ["| phase | command equivalent | wall time | compile | first chunk | device | commit |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, p in phase_log.items():
        commands = "<br>".join(f"`{c}`" for c in p["commands"])
        seconds = lambda key: f"{p[key]:.0f} s" if key in p else "not measured"
        timing.append(f"| {name} | {commands} | {seconds('wall_s')} | {seconds('compile_s')} | {seconds('first_chunk_s')} "
                      f"| {p.get('device', '')} | {p.get('commit', '')} |")
    timing.append("\nCompile: the phase's time tracing, lowering and compiling its programs, or loading them from JAX's "
                  "compilation cache (protocol.json names each program's). First chunk: the wall time of the "
                  "training program's first chunk, its compile included.")
    text = f"{header}\n\n## Phases\n\n" + "\n".join(timing) + "\n\n## Claims against measurements\n\n" + claims_table(rows) + "\n"
    files.write_text(layout.Run(root).report, text)
    return text
