"""Figure 4 and the claim-by-claim numbers of results/README.md, from the metrics of real runs.

Usage: python experiments/report.py RESULTS_DIR
RESULTS_DIR holds library-d32/, library-d8/, transfer-goal-d32/, transfer-speed-d32/ and
transfer-speed-d8/, each with one or more metrics*.json written by `python -m sfjax.run`
(several files of one phase, say one per process, are merged), and figures/figures.json.
Writes figure4_*.png and summary.json there and prints the claims table as Markdown.
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

from sfjax import metrics, plots

SCRATCH = "from scratch"


def load_phase(folder: pathlib.Path) -> dict:
    merged = {}
    for path in sorted(folder.glob("metrics*.json")):
        for agent, m in json.loads(path.read_text()).items():
            if isinstance(m, dict) and agent != "provenance" and agent not in merged:
                merged[agent] = {k: np.asarray(v) if isinstance(v, list) else v for k, v in m.items()}
    return merged


def final(m: dict) -> tuple[float, float]:
    """Final greedy return, averaged over tasks: mean and 95% CI half-width over seeds."""
    mean, half = metrics.mean_ci(m["eval_return"][:, -1, :].mean(-1))
    return float(mean), float(half)


def plateau_step(m: dict, tolerance: float = 1.0) -> int:
    """First evaluation step whose seed-mean return is within ``tolerance`` of the run's best."""
    curve = m["eval_return"].mean(axis=(0, 2))
    return int(m["eval_steps"][np.argmax(curve >= curve.max() - tolerance)])


def plateau_step_95(m: dict) -> int:
    """First evaluation step whose seed-mean return has made 95% of the way from the random agent's
    return to the run's final one."""
    curve = m["eval_return"].mean(axis=(0, 2))
    floor = m["random_return"].mean()
    return int(m["eval_steps"][np.argmax(curve - floor >= 0.95 * (curve[-1] - floor))])


def plateaus(m: dict) -> str:
    return f"{plateau_step_95(m)} (95% of final); {plateau_step(m)} (within 1 of best)"


def fmt(pair, digits: int = 1) -> str:
    return f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"


def main(root: pathlib.Path) -> None:
    phases = {name: load_phase(root / name) for name in
              ("library-d32", "library-d8", "transfer-goal-d32", "transfer-speed-d32", "transfer-speed-d8")}
    titles = {"library-d32": "Skill library (d = 32)", "transfer-goal-d32": "Goal transfer (library d = 32)",
              "transfer-speed-d32": "Speed transfer (library d = 32)", "library-d8": "Skill library (d = 8)",
              "transfer-speed-d8": "Speed transfer (library d = 8)"}
    for name, by_agent in phases.items():
        plots.plot_curves(by_agent, titles[name], root / f"figure4_{name}.png")

    summary, rows = {}, []

    def claim(text, paper, ours_key, ours):
        summary[ours_key] = ours
        rows.append(f"| {text} | {paper} | {ours} |")

    lib = phases["library-d32"]
    for agent in ("representation", "reward", "attached", "no-aux"):
        claim(f"library return at 100K, {agent}", {"representation": "~95, like reward", "reward": "~95",
              "attached": "clearly lower (fails)", "no-aux": "not shown"}[agent], f"library_{agent}", fmt(final(lib[agent])))
    claim("random agent, library goals", "not given", "random_library", f"{lib['representation']['random_return'].mean():.1f}")
    claim("library plateau step (representation)", "~20K", "library_plateau", plateaus(lib["representation"]))
    goal = phases["transfer-goal-d32"]
    for agent in ("representation", "reward", "attached", "no-aux", SCRATCH):
        claim(f"goal transfer return at 10K, {agent}", {"representation": "~90, like reward", "reward": "~90",
              SCRATCH: "not shown"}.get(agent, "not shown"), f"goal_{agent}", fmt(final(goal[agent])))
    for agent in ("representation", "reward"):
        claim(f"goal transfer plateau step, {agent}", "~2K", f"goal_plateau_{agent}", plateaus(goal[agent]))
    claim("random agent, goal tasks", "above the library's random agent", "random_goal", f"{goal['representation']['random_return'].mean():.1f}")
    for d in ("d32", "d8"):
        speed = phases[f"transfer-speed-{d}"]
        for agent in ("representation", "reward", "attached", "no-aux", SCRATCH):
            if agent in speed:
                claim(f"speed transfer return at 10K, {agent} ({d})",
                      {"representation": "high (transfers)", "reward": "fails"}.get(agent, "not shown"),
                      f"speed_{d}_{agent}", fmt(final(speed[agent])))
        claim(f"random agent, speed tasks ({d})", "not given", f"random_speed_{d}", f"{speed['representation']['random_return'].mean():.1f}")
        for agent, m in speed.items():
            if "reward_prediction_nmse" in m:
                claim(f"reward-prediction NMSE of phi^T w' on speed tasks, {agent} ({d})",
                      {"reward": "large (cannot fit)", "representation": "small"}.get(agent, "not given"),
                      f"nmse_speed_{d}_{agent}", fmt(metrics.mean_ci(m["reward_prediction_nmse"].mean(-1)), 3))
    fig_path = root / "figures" / "figures.json"
    if fig_path.exists():
        figs = json.loads(fig_path.read_text())
        for agent, paper in (("representation", "0.3, actions 2 and 6"), ("no-aux", "0.15, actions 2 and 6")):
            i, j = figs[agent]["most_distant_pair"]
            claim(f"largest action-feature distance, {agent} (d = 8, seed {figs['seed']})", paper,
                  f"distance_{agent}", f"{figs[agent]['action_distance'][i][j]:.3f}, actions {i} and {j}")
            for reading, r in figs.get("over_seeds", {}).get(agent, {}).items():
                pair, count = next(iter(r["most_distant_pairs"].items()))
                claim(f"largest action-feature distance, {agent}, {reading} (d = 8, {r['seeds']} seeds)", paper,
                      f"distance_{reading}_{agent}", f"{r['largest_mean']:.3f} ± {r['largest_ci95']:.3f}, "
                      f"most often {pair} ({count} of {r['seeds']} seeds)")
    (root / "summary.json").write_text(json.dumps(summary, indent=1))
    print("| claim | paper | measured (mean ± 95% CI over seeds) |\n| --- | --- | --- |")
    print("\n".join(rows))


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]))
