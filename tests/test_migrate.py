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
    return metrics.AgentMetrics(rng.random((2, 20)), rng.integers(0, 3, (2, 20)), rng.random((2, 20, 3)),
                                rng.random((2, 4, 3)), rng.random((2, 4, 3)), np.arange(1, 5) * 500,
                                metrics.Timing(12.5, 3.0, 100.0))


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
