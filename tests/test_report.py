"""The report's readings of the metrics."""

import pathlib

import numpy as np

from sfjax.storage import files, metrics
from sfjax.phases import report
from sfjax.views import figures


def curve_metrics(curve: list[float], random: float) -> metrics.AgentMetrics:
    """Two seeds whose mean evaluation curve is ``curve`` (one task), the random agent at ``random``."""
    evals = np.asarray(curve)[None, :, None] + np.array([-1.0, 1.0])[:, None, None]
    n = len(curve)
    return metrics.AgentMetrics(np.zeros((2, 10)), np.zeros((2, 10), int), np.zeros((2, 10, 3)), evals,
                                np.full((2, n, 1), random), np.arange(1, n + 1) * 1000, metrics.Timing(1.0, 1.0, 1.0))


def test_plateau_readings_find_the_knee_the_95_percent_step_and_the_best():
    # gain from the random agent (0) to the final return (100): 80% first at 3K, 95% at 5K; within 1
    # of the best (101) first at 6K
    m = curve_metrics([10, 50, 85, 90, 96, 101, 100], random=0.0)
    assert report.plateau_step_fraction(m, 0.8) == 3000
    assert report.plateau_step_95(m) == 5000
    assert report.plateau_step(m) == 6000
    assert report.plateaus(m).startswith("3000 [") and "] (80% of the gain: the knee); 5000 [" in report.plateaus(m)
    # the gain is measured from the random agent's return, not from zero
    assert report.plateau_step_fraction(curve_metrics([10, 50, 85, 90, 96, 101, 100], random=40.0), 0.8) == 4000


def test_a_plateau_readings_interval_spans_what_resampled_seeds_read():
    """Seeds alike read alike: the interval is the point. Seeds apart widen it to readings of
    resamples, which are evaluation steps."""
    alike = curve_metrics([10, 50, 85, 90, 96, 101, 100], random=0.0)
    alike = metrics.AgentMetrics(*(getattr(alike, f) for f in ("episode_return", "episode_task", "losses")),
                                 np.repeat(alike.eval_return[:1], 3, 0), np.repeat(alike.random_return[:1], 3, 0),
                                 alike.eval_steps, alike.timing)
    assert report.seed_interval(alike, report.plateau_step_80) == (3000, 3000)
    fast, slow = [10, 90, 95, 99, 100, 100, 100], [10, 20, 30, 40, 80, 95, 100]
    apart = curve_metrics(fast, 0.0)
    apart = metrics.AgentMetrics(*(getattr(apart, f) for f in ("episode_return", "episode_task", "losses")),
                                 np.asarray([fast, slow], float)[:, :, None], apart.random_return, apart.eval_steps,
                                 apart.timing)
    low, high = report.seed_interval(apart, report.plateau_step_80)
    assert low == 2000 and high == 5000  # the fast seed alone, and the slow seed alone
    assert low <= report.plateau_step_80(apart) <= high


def test_the_most_often_distant_pair_names_every_pair_tied_for_most():
    assert figures.most_often({"a4/a8": 5, "a2/a6": 5}, 10) == "a4/a8 and a2/a6 (5 of 10 seeds each)"
    assert figures.most_often({"a4/a8": 6, "a2/a6": 3, "a0/a1": 1}, 10) == "a4/a8 (6 of 10 seeds)"


CANONICAL = pathlib.Path(__file__).parent.parent / "results" / "protocol-paper"  # the canonical paper run


def test_the_canonical_reports_claims_are_recomputed_from_its_committed_files():
    """Every number of the committed paper run's REPORT.md claims table (and summary.json) is
    computed again from the per-seed files committed beside it, so the table cannot drift from them."""
    rows = report.claims(CANONICAL)
    keys = {key for key, *_ in rows}
    for d in (8, 32):  # every phase and both libraries' Figure 6 distances are among them
        assert {f"library_d{d}_representation", f"goal_d{d}_representation", f"speed_d{d}_representation",
                f"nmse_on-policy_speed_d{d}_representation", f"distance_d{d}_mean_abs_representation"} <= keys, d
    assert "speed_d32_reward" in keys
    assert report.claims_table(rows) in (CANONICAL / "REPORT.md").read_text()
    assert files.read_json(CANONICAL / "summary.json") == {key: ours for key, _, _, ours in rows}


def test_the_committed_w_study_table_is_recomputed_from_its_cells(tmp_path):
    """results/w-study/W_STUDY.md and w_study.json come back from the cells' per-seed metrics alone."""
    import runpy
    import shutil

    study = pathlib.Path(__file__).parents[1] / "results" / "w-study"
    copy = tmp_path / "w-study"
    shutil.copytree(study, copy, ignore=shutil.ignore_patterns("*.png", "eval.csv"))
    (copy / "W_STUDY.md").unlink()
    script = runpy.run_path(str(pathlib.Path(__file__).parents[1] / "experiments" / "w_study.py"))
    assert script["main"](["--out", str(copy), "--table-only", "--no-progress"]) == 0
    assert (copy / "W_STUDY.md").read_text() == (study / "W_STUDY.md").read_text()
    assert files.read_json(copy / "w_study.json")["rows"] == files.read_json(study / "w_study.json")["rows"]


def test_the_committed_dynamics_study_table_is_recomputed_from_its_runs(tmp_path):
    """results/dynamics-study/DYNAMICS.md and dynamics.json come back from the runs' per-seed metrics alone."""
    import runpy
    import shutil

    study = pathlib.Path(__file__).parents[1] / "results" / "dynamics-study"
    copy = tmp_path / "dynamics-study"
    shutil.copytree(study, copy, ignore=shutil.ignore_patterns("*.png"))
    (copy / "DYNAMICS.md").unlink()
    script = runpy.run_path(str(pathlib.Path(__file__).parents[1] / "experiments" / "dynamics_study.py"))
    assert script["main"](["--out", str(copy), "--table-only", "--no-progress"]) == 0
    assert (copy / "DYNAMICS.md").read_text() == (study / "DYNAMICS.md").read_text()
    rows = files.read_json(copy / "dynamics.json")["rows"]
    assert rows == files.read_json(study / "dynamics.json")["rows"]
    assert {r["seeds"] for r in rows} == {10} and len({(r["library"], r["arm"], r["family"]) for r in rows}) == 20
