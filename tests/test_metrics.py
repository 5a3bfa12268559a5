"""metrics.json: one writer and one reader of typed metrics, keyed by agent and role."""


import numpy as np

from sfjax.config import AgentId
from sfjax.storage import files, metrics


def some_metrics(seed: int, measured: bool) -> metrics.AgentMetrics:
    rng = np.random.default_rng(seed)
    found = metrics.Measured(rng.random((2, 3)), rng.random((2, 3))) if measured else metrics.Measured()
    return metrics.AgentMetrics(rng.random((2, 20)), rng.integers(0, 3, (2, 20)), rng.random((2, 20, 3)),
                                rng.random((2, 4, 3)), rng.random((2, 4, 3)), np.arange(1, 5) * 500,
                                metrics.Timing(12.5, 3.0, 100.0, {"step": 1000}), found)


def test_what_the_writer_writes_the_reader_reads_back(tmp_path):
    by_agent = {AgentId("representation", "gpi"): some_metrics(0, True), AgentId("representation", "finetuned"):
                some_metrics(1, True), AgentId("representation", "scratch"): some_metrics(2, False)}
    metrics.write_metrics(tmp_path / "metrics.json", by_agent, {"provenance": {"commit": "x"}, "tasks": ["a", "b", "c"]})
    on_disk = files.read_json(tmp_path / "metrics.json")
    assert list(on_disk) == ["provenance", "tasks", "loss_columns", "representation", "representation fine-tuned",
                             "from scratch"]
    assert on_disk["loss_columns"] == ["L_r", "L_aux", "L_SF"]  # what the losses' three columns are
    assert "reward_prediction_nmse" not in on_disk["from scratch"]  # not measured: left out, not null
    back = metrics.read_metrics(tmp_path / "metrics.json")
    assert list(back) == list(by_agent)
    for agent, m in by_agent.items():
        got = back[agent]
        assert got.timing == m.timing
        for field in ("episode_return", "episode_task", "losses", "eval_return", "random_return", "eval_steps"):
            np.testing.assert_array_equal(getattr(got, field), getattr(m, field))
        for field in ("reward_prediction_nmse", "reward_prediction_nmse_on_policy", "skill_returns"):
            mine, theirs = getattr(m.measured, field), getattr(got.measured, field)
            assert (mine is None and theirs is None) or np.array_equal(mine, theirs)


def test_eval_csv_labels_each_seed_by_its_number(tmp_path):
    """A run of seeds 2 and 3 (--first-seed 2) labels its rows 2 and 3, as a run from 0 labels
    those seeds, so that the shards of one study never clash."""
    import csv

    metrics.write_eval_csv(tmp_path / "eval.csv", {AgentId("representation"): some_metrics(0, False)}, ["a", "b", "c"],
                           first_seed=2)
    with (tmp_path / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted({int(r["seed"]) for r in rows}) == [2, 3] and len(rows) == 2 * 4 * 3


def test_a_commands_summary_gives_cis_the_paper_first_the_random_agent_and_the_ceiling():
    from sfjax import tasks
    from sfjax.cli import commands
    from sfjax.envs import reacher

    by_agent = {AgentId("reward"): some_metrics(3, False), AgentId("representation"): some_metrics(4, False),
                AgentId("representation", "scratch"): some_metrics(5, False)}
    goals = tasks.named_family("library", reacher.ENV).tasks
    line = commands.summary(by_agent, goals, reacher.ENV.episode_length)
    mean, half = metrics.mean_ci(by_agent[AgentId("representation")].final_return.mean(-1))
    assert f"representation {mean:.1f} ± {half:.1f}, reward " in line and line.index("reward") < line.index("from scratch")
    random_return = np.mean([m.random_return.mean() for m in by_agent.values()])
    assert line.endswith(f"random agent {random_return:.1f}; at most 100")  # 1 a step at most, T = 100
    speeds = tasks.named_family("speed", reacher.ENV).tasks
    assert "at most" not in commands.summary(by_agent, speeds, reacher.ENV.episode_length)  # no ceiling to give
