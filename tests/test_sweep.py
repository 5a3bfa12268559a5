"""Sweeps: a grid of configs in one program, each cell as its config trained alone."""

import json
import pathlib
import shutil
import runpy

import jax
import numpy as np
import pytest

from sfjax.envs import reacher
from sfjax import api, run, tasks
from sfjax.api import inputs
from sfjax.config import AgentId
from sfjax.phases import sweep
from sfjax.phases.library import run_library
from sfjax.storage import files, layout, metrics, stored
from stubs import CFG, STUB

RESULTS = pathlib.Path(__file__).parent.parent / "results"
GRID = {"learning_rate": [5e-4, 1e-3]}  # two groups of one program, a cell each
FAMILY = tasks.TaskSet("stub", tasks.stack([tasks.speed_task(1.0, 0.0), tasks.goal_task(0.05, 0.0)]), ["s0", "s1"])


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The grid on the stub env, 2 seeds, then each cell's transfer to FAMILY, as run_sweep runs it."""
    out = tmp_path_factory.mktemp("sweep")
    rows = sweep.run_sweep(CFG, ["representation"], GRID, 2, out, STUB, FAMILY, 2_000, progress=False)
    return out, rows


def test_the_grid_is_every_combination_named_as_run_folders():
    grid = {"lambda_aux": [0.0, 0.1], "learning_rate": [5e-4, 1e-3]}
    assert sweep.cells(grid) == [{"lambda_aux": a, "learning_rate": lr} for a in (0.0, 0.1) for lr in (5e-4, 1e-3)]
    assert layout.cell_name({"lambda_aux": 0.1, "d": 8}) == "lambda_aux0.1-d8"
    configs = sweep.cell_configs(CFG, ["representation", "reward"], {"lambda_aux": [0.5]})
    assert {a.agent: c.lambda_aux for a, c in configs.items()} == {"representation": 0.5, "reward": 0.5}
    assert configs[AgentId("reward", run="lambda_aux0.5")].features == "reward"


def test_each_cell_equals_its_config_trained_alone_bit_for_bit(swept, tmp_path):
    """The two cells, groups of one program: each one's metrics and parameters equal those of its
    config's library trained alone by ``library.run_library``."""
    out, _ = swept
    configs = sweep.cell_configs(CFG, ["representation"], GRID)
    for cell in sweep.cells(GRID):
        name = layout.cell_name(cell)
        run_library(configs[AgentId("representation", run=name)], ["representation"], 2, tmp_path / name, STUB,
                    progress=False)
        a = metrics.read_metrics(out / name / "metrics.json")[AgentId("representation")]
        b = metrics.read_metrics(tmp_path / name / "metrics.json")[AgentId("representation")]
        for field in ("episode_return", "losses", "eval_return", "random_return"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=f"{name} {field}")
        jax.tree.map(np.testing.assert_array_equal, stored.load_library(out / name / "library", STUB).params,
                     stored.load_library(tmp_path / name / "library", STUB).params)


def test_loss_weight_cells_equal_the_library_commands_variants_bit_for_bit(tmp_path):
    """Cells that differ by a loss weight alone are variants of one group, the program ``library``
    runs for agents that differ the same way: lambda_aux 0.005 and 0 are the representation and
    no-aux agents. (Against a lone run of one of them, a group of one variant, only rounding
    differs: XLA vectorises a variant axis of 2 otherwise than one of 1.)"""
    sweep.run_sweep(CFG, ["representation"], {"lambda_aux": [0.005, 0.0]}, 2, tmp_path / "sweep", STUB, progress=False)
    run_library(CFG, ["representation", "no-aux"], 2, tmp_path / "library", STUB, progress=False)
    alone = metrics.read_metrics(tmp_path / "library" / "metrics.json")
    for cell, agent in (("lambda_aux0.005", "representation"), ("lambda_aux0", "no-aux")):
        a = metrics.read_metrics(tmp_path / "sweep" / cell / "metrics.json")[AgentId("representation")]
        for field in ("episode_return", "losses", "eval_return"):
            np.testing.assert_array_equal(getattr(a, field), getattr(alone[AgentId(agent)], field), err_msg=f"{cell} {field}")
        jax.tree.map(np.testing.assert_array_equal,
                     stored.load_library(tmp_path / "sweep" / cell / "library", STUB).params["representation"],
                     stored.load_library(tmp_path / "library" / "library", STUB).params[agent])


def test_the_table_and_plots_come_from_each_cells_metrics_and_a_rerun_trains_nothing(swept):
    out, rows = swept
    assert [(r["learning_rate"], r["agent"]) for r in rows] == [(5e-4, "representation"), (1e-3, "representation")]
    last = layout.cell_name(sweep.cells(GRID)[1])
    m = metrics.read_metrics(out / last / "metrics.json")[AgentId("representation")]
    assert rows[1]["library_per_seed"] == pytest.approx(m.final_return.mean(-1).tolist())
    assert rows[1]["library_return"] == pytest.approx(np.mean(rows[1]["library_per_seed"]))
    moved = metrics.read_metrics(out / last / "transfer-stub" / "metrics.json")[AgentId("representation", "gpi")]
    assert rows[1]["stub_per_seed"] == pytest.approx(moved.final_return.mean(-1).tolist())
    header = (out / "sweep.csv").read_text().splitlines()[0]
    assert header == "learning_rate,agent,library_return,library_ci95,stub_return,stub_ci95"
    assert (out / "sweep_learning_rate.png").exists() and files.read_json(out / layout.SWEEP_LOG) == {"done": ["library", "transfer"]}
    stamp = (out / last / "metrics.json").stat().st_mtime_ns
    again = sweep.run_sweep(CFG, ["representation"], GRID, 2, out, STUB, FAMILY, 2_000, progress=False)
    assert again == rows and (out / last / "metrics.json").stat().st_mtime_ns == stamp  # finished phases skipped


def test_a_damaged_cell_with_the_transfer_pending_is_written_again_from_the_checkpoint(swept, tmp_path, capsys):
    """One changed digit in a cell's metrics.json while the transfer phase is pending: --resume writes
    that cell again from the library phase's final checkpoint (it needed --force of the whole sweep)."""
    out, rows = swept
    copy = tmp_path / "sweep"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns(".lock"))
    files.write_json(copy / layout.SWEEP_LOG, {"done": ["library"]})
    cell = copy / layout.cell_name(sweep.cells(GRID)[0]) / "metrics.json"
    intact = cell.read_bytes()
    text = cell.read_text()
    at = text.index('"final_return"') + 20
    at = next(i for i in range(at, len(text)) if text[i] in "123456789")
    cell.write_text(text[:at] + str(int(text[at]) - 1) + text[at + 1:])
    again = sweep.run_sweep(CFG, ["representation"], GRID, 2, copy, STUB, FAMILY, 2_000, progress=False)
    assert again == rows and cell.read_bytes() == intact
    assert "writing cells" in capsys.readouterr().err


def test_two_swept_fields_get_a_heat_map_per_agent_and_phase(tmp_path):
    grid = {"lambda_aux": [0.0, 0.1], "d": [4, 8]}
    rows = [{**cell, "agent": "representation", "library_per_seed": [float(i), float(i) + 1]}
            for i, cell in enumerate(sweep.cells(grid))]
    sweep.plot(rows, grid, ["representation"], tmp_path)
    assert {p.name for p in tmp_path.glob("*.png")} == {"sweep_lambda_aux.png", "sweep_d.png", "sweep_heatmap.png"}


@pytest.mark.parametrize("flags, message", [
    ([], "at least one field to sweep"), (["--set", "d=8,8"], "listed twice"), (["--set", "steps=100,200"], "--steps"),
    (["--set", "gamma=0.5,1.5"], "invalid config value for gamma"), (["--set", "eval_every=500,1000"], "the preset"),
    (["--set", "fast_compile=true,false"], "the cells compile as one program"),
    (["--set", "d=" + ",".join(map(str, range(1, 41))), "--set", "hidden=" + ",".join(map(str, range(1, 41)))],
     "1600 cells, more than 1000"), (["--set", "d=8", "--then", "transfer"], "go together"),
])
def test_a_bad_grid_exits_2_before_anything_compiles(flags, message, capsys, tmp_path):
    assert run.main(["sweep", "--preset", "tiny", "--out", str(tmp_path), *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())  # nothing claimed


def test_the_api_checks_the_grid_as_the_command_line_does(tmp_path):
    with pytest.raises(inputs.InputError, match="listed twice"):
        api.sweep({"d": [8, 8]}, out=tmp_path)
    with pytest.raises(ValueError, match="invalid config value for gamma"):
        api.sweep({"gamma": [0.5, 1.5]}, out=tmp_path)


def test_every_committed_sweep_table_is_recomputed_from_its_cells_metrics(tmp_path):
    """sweep.csv under results/ can never drift from the per-cell metrics committed beside it."""
    folders = sorted(path.parent for path in RESULTS.glob("**/sweep.csv"))
    assert folders
    for folder in folders:
        settings = json.loads((folder / "run.json").read_text())["settings"]
        family = settings["family"] and tasks.named_family(settings["family"], reacher.ENV)
        sweep.write_table(tmp_path / "sweep.csv", sweep.table(folder, settings["grid"], settings["agents"], family))
        assert (tmp_path / "sweep.csv").read_text() == (folder / "sweep.csv").read_text(), folder


def test_the_committed_sensitivity_table_is_recomputed_from_its_cells_and_the_reward_agent():
    """results/sensitivity/SENSITIVITY.md (experiments/sensitivity_table.py) from the per-seed
    metrics committed beside it: every cell's and the reward agent's numbers, the Welch tests too."""
    table = runpy.run_path(str(RESULTS.parent / "experiments" / "sensitivity_table.py"))
    rows = table["rows"](RESULTS / "sensitivity")
    assert len(rows) == 7 and rows[0]["agent"] == "reward"  # the reward agent and the six cells
    assert table["markdown"](rows) == (RESULTS / "sensitivity" / "SENSITIVITY.md").read_text()


def test_resume_any_code_reaches_the_sweeps_checkpoints(tmp_path, monkeypatch):
    """`sweep --resume --resume-any-code` hands the flag to the checkpoints of its training program
    (without it, a sweep stopped under other code could never resume)."""
    from sfjax.loop import driver

    class Stop(Exception):
        pass

    seen = []

    def stop_at_training(*args, any_code=False, **kwargs):
        seen.append(any_code)
        raise Stop

    monkeypatch.setattr(driver, "train_groups", stop_at_training)
    for flags in ([], ["--resume", "--resume-any-code"]):
        with pytest.raises(Stop):
            run.main(["sweep", "--preset", "tiny", "--set", "lambda_aux=0,0.1", "--out", str(tmp_path),
                      "--progress", "off", *flags])
    assert seen == [False, True]
