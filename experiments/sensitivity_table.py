"""The speed-transfer claim's sensitivity as one table: every cell of the representation agent's
sweep (experiments/sensitivity_study.sh) against the reward agent trained beside it.

Usage: python experiments/sensitivity_table.py STUDY_DIR
Reads STUDY_DIR/sweep-*-then-speed/ (the cells' libraries and speed transfers), STUDY_DIR/library-d32/
and STUDY_DIR/transfer-speed-d32/ (the reward agent's), and writes STUDY_DIR/SENSITIVITY.md and
sensitivity.json: per cell the library return, the speed tasks' GPI return, its difference from
the reward agent's with Welch's t-test over seeds, the learner from scratch and the on-policy NMSE.
The learner from scratch is the representation agent (its loss weights) with the library's other
settings: one per d, the same in every lambda_aux cell of that d.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
from scipy import stats

from sfjax.config import AgentId
from sfjax.phases import sweep
from sfjax.storage import files, layout, metrics
from sfjax.phases import report
from sfjax.views import plots

GPI, SCRATCH = AgentId("representation", "gpi"), AgentId("representation", "scratch")
REWARD = AgentId("reward", "gpi")


def per_seed(m: metrics.AgentMetrics) -> np.ndarray:
    return m.final_return.mean(-1)


def nmse(m: metrics.AgentMetrics) -> str:
    return report.fmt(metrics.mean_ci(m.measured.reward_prediction_nmse_on_policy.mean(-1)), 3)


def row(agent: str, cell: dict, library: metrics.AgentMetrics, moved: dict, gpi: AgentId) -> dict:
    """One agent's library and transfer (``moved``, its GPI agent ``gpi``) as a row of the table."""
    return {"agent": agent, **cell, "library": report.fmt(report.final(library)),
            "speed_gpi": report.fmt(report.final(moved[gpi])), "speed_gpi_per_seed": per_seed(moved[gpi]).tolist(),
            "minus_reward": "", "welch_p": "", "speed_scratch": report.fmt(report.final(moved[SCRATCH])),
            "nmse_on_policy": nmse(moved[gpi])}


def rows(study: pathlib.Path) -> list[dict]:
    """The reward agent's row, then one row per cell of the sweep, in the grid's order."""
    (swept,) = study.glob("sweep-*-then-*")
    settings = files.read_json(swept / "run.json")["settings"]
    grid, family = settings["grid"], settings["family"]
    reward = report.load_phase(study / f"transfer-{family}-d32")
    out = [row("reward", {field: "" for field in grid}, report.load_phase(study / "library-d32")[AgentId("reward")],
               reward, REWARD)]
    baseline = per_seed(reward[REWARD])
    for cell in sweep.cells(grid):
        name = layout.cell_name(cell)
        found = row("representation", cell, report.load_phase(swept / name)[AgentId("representation")],
                    report.load_phase(swept / name / f"transfer-{family}"), GPI)
        gpi = np.asarray(found["speed_gpi_per_seed"])
        found["minus_reward"] = f"{gpi.mean() - baseline.mean():+.1f}"
        found["welch_p"] = f"{stats.ttest_ind(gpi, baseline, equal_var=False).pvalue:.1g}"
        out.append(found)
    return out


COLUMNS = {"library": "library return", "speed_gpi": "speed, GPI", "minus_reward": "GPI minus reward features'",
           "welch_p": "Welch p", "speed_scratch": "speed, from scratch", "nmse_on_policy": "speed, on-policy NMSE of phi^T w'"}


def markdown(rows: list[dict]) -> str:
    fields = [k for k in rows[0] if k not in (*COLUMNS, "agent", "speed_gpi_per_seed")]  # the swept ones
    head = ["agent", *fields, *COLUMNS.values()]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([r["agent"], *(str(r[f]) for f in [*fields, *COLUMNS])]) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path: pathlib.Path) -> None:
    """The speed tasks' GPI return against lambda_aux, a line per d, the reward agent's as a flat
    line beside them (its features have neither field)."""
    swept = [r for r in rows if r["agent"] == "representation"]
    values = sorted({r["lambda_aux"] for r in swept})
    curves = {}
    for d in sorted({r.get("d") for r in swept}, key=str):  # a line per d where d is swept
        by_value = {r["lambda_aux"]: np.asarray(r["speed_gpi_per_seed"]) for r in swept if r.get("d") == d}
        label = "representation" + ("" if d is None else f", d = {d}")
        curves[(label, "speed tasks, GPI")] = [by_value[v] for v in values]
    curves[("reward", "speed tasks, GPI")] = [np.asarray(rows[0]["speed_gpi_per_seed"])] * len(values)
    plots.plot_sweep("lambda_aux", values, curves, ["speed tasks, GPI"], path, "a cell each")


def write(study: pathlib.Path) -> str:
    found = rows(study)
    files.write_json(study / "sensitivity.json", found)
    plot(found, study / "sensitivity.png")
    text = markdown(found)
    files.write_text(study / "SENSITIVITY.md", text)
    return text


if __name__ == "__main__":
    print(write(pathlib.Path(sys.argv[1])))
