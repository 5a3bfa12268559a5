"""Files of older sfjax: refused in one line naming experiments/migrate_results.py, read as today's
once it has rewritten them, their numbers as written."""

import dataclasses
import json
import pathlib
import runpy

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest

from sfjax import config, tasks
from sfjax.config import AgentId
from sfjax.envs import reacher
from sfjax.learning.agent import make_agent
from sfjax.storage import files, metrics, stored

MIGRATE = runpy.run_path(str(pathlib.Path(__file__).parents[1] / "experiments" / "migrate_results.py"))
CFG = config.Config(d=4, hidden=8, aux_hidden=8, steps=500, eval_every=500)


def some_metrics(seed: int) -> metrics.AgentMetrics:
    rng = np.random.default_rng(seed)
    floats = lambda *shape: rng.random(shape, np.float32) * 100
    return metrics.AgentMetrics(floats(2, 20), rng.integers(0, 3, (2, 20), np.int32), floats(2, 20, 3), floats(2, 4, 3),
                                floats(2, 4, 3), np.arange(1, 5) * 500, metrics.Timing(12.5, 3.0, 100.0),
                                metrics.Measured(floats(2, 3), rng.random((2, 3))))  # one float32, one float64


def write_with_its_curves(path: pathlib.Path, by_agent: dict) -> None:
    """metrics.json as sfjax wrote it before curves.npz: every array in it, float32 values as float64."""
    entry = lambda a, m: {**{k: getattr(m, k).tolist() for k in (*metrics.CURVES, "eval_steps")},
                          **dataclasses.asdict(m.timing), **{k: v.tolist() for k, v in dataclasses.asdict(m.measured).items()
                                                             if v is not None}, "agent": a.agent, "role": a.role}
    files.write_json(path, {"provenance": {"commit": "x"}, "arm": reacher.ENV.arm, "loss_columns": list(metrics.LOSSES),
                            **{a.name: entry(a, m) for a, m in by_agent.items()}})


def test_a_metrics_file_holding_its_curves_is_refused_then_migrated_every_value_equal(tmp_path, capsys):
    by_agent = {AgentId("representation", "gpi"): some_metrics(0), AgentId("representation", "scratch"): some_metrics(1)}
    write_with_its_curves(tmp_path / "metrics.json", by_agent)
    with pytest.raises(files.DamagedFile, match="older sfjax .it holds its curves itself.*migrate_results.py FOLDER"):
        metrics.read_metrics(tmp_path / "metrics.json")
    assert MIGRATE["main"]([str(tmp_path)]) == 0
    moved = sum(np.size(getattr(m, k)) for m in by_agent.values() for k in metrics.CURVES)
    assert f"{moved} values of curves moved from metrics.json to curves.npz" in capsys.readouterr().out
    back = metrics.read_metrics(tmp_path / "metrics.json")
    assert list(back) == list(by_agent)
    for agent, m in by_agent.items():
        for k in (*metrics.CURVES, "eval_steps"):
            np.testing.assert_array_equal(getattr(back[agent], k), getattr(m, k))
        for k in ("reward_prediction_nmse", "reward_prediction_nmse_on_policy"):  # float32 or not, as it was
            np.testing.assert_array_equal(getattr(back[agent].measured, k), getattr(m.measured, k))
        assert back[agent].timing == m.timing
    assert files.read_json(tmp_path / "metrics.json")["provenance"] == {"commit": "x"}
    assert MIGRATE["main"]([str(tmp_path)]) == 0 and "0 files rewritten" in capsys.readouterr().out  # once


def test_a_png_of_full_colour_is_saved_again_in_a_palette_that_shows_the_same_plot(tmp_path):
    from PIL import Image

    pixels = np.full((60, 80, 4), 255, np.uint8)
    pixels[20:40, :, :3] = (31, 119, 180)  # a line of matplotlib's first colour
    Image.fromarray(pixels, "RGBA").save(tmp_path / "plot.png")
    assert MIGRATE["migrate_png"](tmp_path / "plot.png") is True
    with Image.open(tmp_path / "plot.png") as image:
        assert image.mode == "P"
        np.testing.assert_array_equal(np.asarray(image.convert("RGB")), pixels[..., :3])
    assert MIGRATE["migrate_png"](tmp_path / "plot.png") is False


def test_a_metrics_file_without_roles_is_refused_then_migrated_with_each_agents_role(tmp_path):
    folder = tmp_path / "transfer-goal-d8"
    folder.mkdir()
    by_agent = {AgentId("representation", "gpi"): some_metrics(0), AgentId("no-aux", "finetuned"): some_metrics(1),
                AgentId("representation", "scratch"): some_metrics(2)}
    metrics.write_metrics(folder / "metrics.json", by_agent, {"provenance": {"commit": "x"}})
    entries = files.read_json(folder / "metrics.json")
    for entry in (e for e in entries.values() if isinstance(e, dict)):
        for key in ("agent", "role"):
            entry.pop(key, None)
    files.write_json(folder / "metrics.json", entries)
    with pytest.raises(files.DamagedFile, match="older sfjax .*migrate_results.py"):
        metrics.read_metrics(folder / "metrics.json")
    assert MIGRATE["main"]([str(tmp_path)]) == 0
    back = metrics.read_metrics(folder / "metrics.json")
    assert list(back) == list(by_agent)
    for agent, m in by_agent.items():
        np.testing.assert_array_equal(back[agent].eval_return, m.eval_return)
    assert MIGRATE["migrate_json"](folder / "metrics.json") is False  # once


def save_old_library(path: pathlib.Path, meta: dict, params: dict) -> None:
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        ckpt.save(path.absolute(), args=ocp.args.Composite(params=ocp.args.StandardSave(params),
                                                           meta=ocp.args.JsonSave(meta)))


@pytest.mark.parametrize("format", [1, 2])
def test_a_library_of_an_older_format_is_refused_then_migrated_as_it_was_trained(tmp_path, format):
    """Format 1 stored one config for all agents, format 2 each agent's without its loss weights;
    both predate ``forced`` and were trained unforced: the migrated library loads so."""
    configs = config.agent_configs(CFG, ["no-aux", "representation"])
    library = tasks.named_family("library", reacher.ENV)
    agent = make_agent(configs["representation"], reacher.ENV, library.tasks, 5)
    params = {a: jax.tree.map(lambda x: np.stack([x, x]), agent.init_params(jax.random.key(i)))
              for i, a in enumerate(configs)}
    fields = lambda c: {k: v for k, v in dataclasses.asdict(c).items() if k not in (*config.LOSS_WEIGHTS, "forced")}
    meta = {"format": format, "agents": list(configs), "family": "library", "tasks": tasks.to_json(library.tasks),
            "seeds": 2}
    meta.update({"config": fields(CFG)} if format == 1 else {"configs": {a: fields(c) for a, c in configs.items()}})
    save_old_library(tmp_path / "library", meta, params)
    with pytest.raises(stored.LibraryError, match=f"format {format}, written by older sfjax.*migrate_results.py"):
        stored.load_library(tmp_path / "library", reacher.ENV)
    assert MIGRATE["main"]([str(tmp_path)]) == 0
    back = stored.load_library(tmp_path / "library", reacher.ENV)
    assert back.configs == {a: dataclasses.replace(c, forced=False) for a, c in configs.items()}
    assert back.configs["no-aux"].lambda_aux == 0.0 and back.first_seed == 0
    jax.tree.map(np.testing.assert_array_equal, back.params, params)


def test_a_protocol_phase_without_its_device_takes_its_run_folders(tmp_path):
    """Phases logged before the log kept device, commit and folders report those of their run
    folder's provenance once migrated (a phase without a run folder of its own: "not recorded"),
    and the folders the protocol always wrote that are there; a first chunk's time logged as
    compile_s is named first_chunk_s."""
    (tmp_path / "library-d32").mkdir()
    files.write_json(tmp_path / "library-d32" / "metrics.json", {"provenance": {"device": "H100", "commit": "abc"}})
    (tmp_path / "protocol.json").write_text(json.dumps({"preset": "tiny", "phases": {
        "libraries": {"wall_s": 1.0}, "figures": {"wall_s": 2.0},
        "transfers": {"device": "cpu", "commit": "def", "compile_s": 3.0}}}))
    assert MIGRATE["main"]([str(tmp_path)]) == 0
    phases = files.read_json(tmp_path / "protocol.json")["phases"]
    assert phases["libraries"] == {"wall_s": 1.0, "device": "H100", "commit": "abc",
                                   "folders": [[32, "library", "library-d32"]]}  # the folders there, as it wrote them
    assert phases["figures"] == {"wall_s": 2.0, "device": "not recorded", "commit": "not recorded", "folders": []}
    # the compile_s of older logs was the first chunk's wall time
    assert phases["transfers"] == {"device": "cpu", "commit": "def", "first_chunk_s": 3.0, "folders": []}
