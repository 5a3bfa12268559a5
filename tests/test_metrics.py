"""metrics.json and curves.npz: one writer and one reader of typed metrics, keyed by agent and role."""

import json

import numpy as np
import pytest

from sfjax.config import AgentId
from sfjax.storage import files, metrics


def some_metrics(seed: int, measured: bool) -> metrics.AgentMetrics:
    """Float32 arrays and int32 tasks, as a run's programs return them."""
    rng = np.random.default_rng(seed)
    floats = lambda *shape: rng.random(shape, np.float32) * 100
    found = metrics.Measured(floats(2, 3), floats(2, 3)) if measured else metrics.Measured()
    return metrics.AgentMetrics(floats(2, 20), rng.integers(0, 3, (2, 20), np.int32), floats(2, 20, 3), floats(2, 4, 3),
                                floats(2, 4, 3), np.arange(1, 5) * 500, metrics.Timing(12.5, 3.0, 100.0, {"step": 1000}),
                                found)


def test_what_the_writer_writes_the_reader_reads_back(tmp_path):
    by_agent = {AgentId("representation", "gpi"): some_metrics(0, True), AgentId("representation", "finetuned"):
                some_metrics(1, True), AgentId("representation", "scratch"): some_metrics(2, False)}
    metrics.write_metrics(tmp_path / "metrics.json", by_agent, {"provenance": {"commit": "x"}, "tasks": ["a", "b", "c"]})
    on_disk = files.read_json(tmp_path / "metrics.json")
    assert list(on_disk) == ["provenance", "tasks", "loss_columns", "curves", "representation",
                             "representation fine-tuned", "from scratch"]
    assert on_disk["loss_columns"] == ["L_r", "L_aux", "L_SF"]  # what the losses' three columns are
    assert "reward_prediction_nmse" not in on_disk["from scratch"]  # not measured: left out, not null
    for agent, m in by_agent.items():  # the curves are in curves.npz alone, the final returns in both
        assert not set(metrics.CURVES) & set(on_disk[agent.name]), agent
        np.testing.assert_array_equal(np.float32(on_disk[agent.name]["final_return"]), m.final_return)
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


def test_float32_numbers_are_written_short_and_read_back_as_the_same_float32(tmp_path):
    m = some_metrics(0, True)
    metrics.write_metrics(tmp_path / "metrics.json", {AgentId("representation"): m}, {})
    text = (tmp_path / "metrics.json").read_text()
    entry = json.loads(text)["representation"]
    assert set(entry["float32"]) == {"final_return", "reward_prediction_nmse", "reward_prediction_nmse_on_policy"}
    value = float(m.final_return[0, 0])  # float32's value in float64: 16 or more digits
    assert repr(value) not in text and repr(float(str(np.float32(value)))) in text
    back = metrics.read_metrics(tmp_path / "metrics.json")[AgentId("representation")]
    assert back.measured.reward_prediction_nmse.dtype == np.float64  # as JSON reads numbers
    np.testing.assert_array_equal(back.measured.reward_prediction_nmse.astype(np.float32), m.measured.reward_prediction_nmse)
    assert max(map(len, text.splitlines())) < 200  # a line per key and per row of an array


@pytest.mark.parametrize("damage", ["missing", "other array", "truncated"])
def test_curves_unlike_their_digests_are_refused_in_one_line(tmp_path, damage):
    by_agent = {AgentId("representation"): some_metrics(0, False)}
    metrics.write_metrics(tmp_path / "metrics.json", by_agent, {})
    curves = tmp_path / "curves.npz"
    if damage == "missing":
        curves.unlink()
    elif damage == "other array":  # a whole, valid npz whose values are not the ones written
        arrays = dict(np.load(curves))
        arrays["representation/losses"] = arrays["representation/losses"] + 1
        np.savez_compressed(curves, **arrays)
    else:
        curves.write_bytes(curves.read_bytes()[:-40])
    with pytest.raises(files.DamagedFile) as err:
        metrics.read_metrics(tmp_path / "metrics.json")
    assert "curves.npz" in str(err.value) and "\n" not in str(err.value)
    assert ("representation/losses" in str(err.value)) == (damage == "other array")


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
