"""The whole protocol as one command (tiny preset): every phase, REPORT.md from the metrics, resume."""

import json
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sfjax import config
from sfjax.envs import reacher
from sfjax.phases import protocol
from sfjax.storage import files, layout, metrics
from sfjax.phases import report

CMD = [sys.executable, "-m", "sfjax.run", "protocol", "--preset", "tiny", "--no-progress"]


@pytest.fixture(scope="module")
def protocol_runs(tmp_path_factory, child_env, killed_once):
    """An uninterrupted tiny protocol, and one killed in its transfers phase and resumed. The killed
    run starts from the reference's finished libraries and figures, as a kill in the transfers (the
    last phase) leaves them (running them again would test nothing more)."""
    root = tmp_path_factory.mktemp("protocol")
    ref, killed = root / "ref", root / "killed"
    subprocess.run(CMD + ["--out", str(ref)], check=True, env=child_env, capture_output=True)
    for d in protocol.LIBRARIES:
        shutil.copytree(ref / f"library-d{d}", killed / f"library-d{d}")  # the figures are under each library
    log = files.read_json(ref / layout.PROTOCOL_LOG)
    assert list(log["phases"]) == ["libraries", "figures", "transfers"]
    done = {k: log["phases"][k] for k in ("libraries", "figures")}
    files.write_json(killed / layout.PROTOCOL_LOG, {**log, "phases": done})
    shutil.copy(ref / layout.MARKER, killed / layout.MARKER)  # the protocol's claim on its folder
    killed_once(CMD + ["--out", str(killed), "--resume"], killed / "state" / "transfers" / "1")
    assert "transfers" not in json.loads((killed / "protocol.json").read_text())["phases"]
    subprocess.run(CMD + ["--out", str(killed), "--resume"], check=True, env=child_env, capture_output=True)
    return ref, killed


def claims_of(report_md: str) -> list[str]:
    return report_md.split("## Claims against measurements")[1].strip().splitlines()


@pytest.mark.slow
def test_a_resumed_protocols_timings_count_the_killed_runs_training(protocol_runs):
    """The transfers phase, killed after its first chunk and resumed: its metrics and protocol.json
    add the killed run's training time to the resumed run's (they counted the resumed part alone)."""
    _, killed = protocol_runs
    m = files.read_json(killed / "transfer-goal-d32-finetune" / "metrics.json")["representation"]
    earlier = m["resumed"]["earlier_s"]
    assert earlier > 0 and m["wall_s"] > earlier
    assert files.read_json(killed / layout.PROTOCOL_LOG)["phases"]["transfers"]["wall_s"] >= m["wall_s"]


@pytest.mark.slow
def test_every_phase_writes_its_run_folder(protocol_runs):
    ref, _ = protocol_runs
    for folder in ("library-d32", "library-d8", "transfer-goal-d32-finetune", "transfer-speed-d32-finetune",
                   "transfer-goal-d8-finetune", "transfer-speed-d8-finetune"):
        assert (ref / folder / "metrics.json").exists(), folder
    assert all((ref / f"library-d{d}" / "figures" / "figures.json").exists() for d in (8, 32))
    assert (ref / "library-d32" / "library").is_dir() and (ref / "figure4_library-d32.png").exists()
    agents = json.loads((ref / "transfer-speed-d8-finetune" / "metrics.json").read_text())
    assert {"representation", "no-aux", "from scratch", "representation fine-tuned"} <= set(agents)
    reward = json.loads((ref / "transfer-speed-d32-finetune" / "metrics.json").read_text())["reward fine-tuned"]
    for key in ("reward_prediction_nmse", "reward_prediction_nmse_on_policy"):  # reward features fine-tuned
        assert np.shape(reward[key]) == (2, 8) and np.all(np.isfinite(reward[key])), key


@pytest.mark.slow
def test_report_rows_come_from_the_metrics(protocol_runs):
    ref, _ = protocol_runs
    text = (ref / "REPORT.md").read_text()
    summary = files.read_json(ref / "summary.json")
    for phase in ("libraries", "transfers", "figures"):
        assert re.search(rf"\| {phase} \| `python -m sfjax.run .*\| \d+ s \| \d+ s \| cpu \| [^|]+ \|", text), phase
    rows = claims_of(text)[2:]
    assert len(rows) == len(summary) >= 40
    assert all(row.count("|") == 4 and row.split("|")[3].strip() for row in rows)
    # recompute some from the run folders, independently of sfjax.phases.report
    lib = json.loads((ref / "library-d32" / "metrics.json").read_text())
    for agent in ("representation", "reward", "attached", "no-aux"):
        per_seed = np.asarray(lib[agent]["final_return"]).mean(-1)
        assert summary[f"library_d32_{agent}"] == report.fmt(metrics.mean_ci(per_seed))
    speed = json.loads((ref / "transfer-speed-d8-finetune" / "metrics.json").read_text())
    nmse = np.asarray(speed["representation"]["reward_prediction_nmse_on_policy"]).mean(-1)
    assert summary["nmse_on-policy_speed_d8_representation"] == report.fmt(metrics.mean_ci(nmse), 3)
    for d in (8, 32):
        figs = json.loads((ref / f"library-d{d}" / "figures" / "figures.json").read_text())["over_seeds"]["no-aux"]
        largest = figs["mean_abs"]["largest_per_seed"]
        assert summary[f"distance_d{d}_mean_abs_no-aux"].startswith(report.fmt(metrics.mean_ci(np.asarray(largest)), 3))


@pytest.mark.slow
def test_killed_and_resumed_protocol_reports_the_same_numbers(protocol_runs):
    ref, killed = protocol_runs
    assert claims_of((killed / "REPORT.md").read_text()) == claims_of((ref / "REPORT.md").read_text())
    assert json.loads((killed / "summary.json").read_text()) == json.loads((ref / "summary.json").read_text())


@pytest.mark.slow
def test_an_existing_protocol_folder_needs_resume_or_force(protocol_runs, capsys):
    from sfjax import run

    ref, _ = protocol_runs
    assert run.main(["protocol", "--preset", "tiny", "--out", str(ref)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert run.main(["protocol", "--preset", "quick", "--out", str(ref), "--resume"]) == 2
    assert "preset: was 'tiny', now 'quick'" in capsys.readouterr().err


@pytest.mark.parametrize("preset", ["paper", "quick", "tiny"])
def test_every_preset_drives_its_phases_and_reports(preset, tmp_path, monkeypatch):
    """The driver alone (phases stubbed, nothing trained) for every preset: the paper preset
    sets no step count of its own, which once broke the progress bar before any phase ran."""
    ran = []
    stub = lambda name: lambda p, out, progress, **_: ran.append((name, p)) or protocol.Ran([], [f"python -m sfjax.run {name}"])
    monkeypatch.setattr(protocol, "PHASES", {name: stub(name) for name in protocol.PHASES})
    protocol.run_protocol(preset, tmp_path, reacher.ENV, progress=True)
    assert [name for name, _ in ran] == ["libraries", "figures", "transfers"]
    assert all(p is config.PRESETS[preset] for _, p in ran)
    assert protocol.phase_steps(config.PRESETS[preset])["libraries"] > 0
    logged = json.loads((tmp_path / "protocol.json").read_text())["phases"]
    assert set(logged) == set(protocol.PHASES)
    assert all({"compile_s", "compiles", "first_chunk_s"} <= set(phase) for phase in logged.values())
    report_md = (tmp_path / "REPORT.md").read_text()
    assert "| compile | first chunk |" in report_md
    assert f"preset {preset}" in report_md
    assert ("numbers mean nothing" in report_md.split("## Phases")[0]) == (preset == "tiny")


def test_lines_progress_names_each_phase(tmp_path, monkeypatch, capsys):
    """--progress lines (for log files): a line as each phase starts, none carriage-returned."""
    stub = lambda p, out, progress, **_: protocol.Ran([], ["python -m sfjax.run stub"])
    monkeypatch.setattr(protocol, "PHASES", {name: stub for name in protocol.PHASES})
    protocol.run_protocol("tiny", tmp_path, reacher.ENV, progress="lines")
    err = capsys.readouterr().err
    assert "\r" not in err
    started = [line.split(":")[0] for line in err.splitlines() if line.startswith("protocol [")]
    assert started == ["protocol [1/3] libraries", "protocol [2/3] figures", "protocol [3/3] transfers"]


@pytest.fixture
def stubbed_driver(monkeypatch):
    """The driver alone, its phases stubbed: returns the list of the phases that ran, in order."""
    events = []
    stub = lambda name: lambda p, out, progress, **_: events.append(name) or protocol.Ran([], [f"python -m sfjax.run {name}"])
    monkeypatch.setattr(protocol, "PHASES", {name: stub(name) for name in protocol.PHASES})
    return events


PHASE_NAMES = ["libraries", "figures", "transfers"]


def test_until_stops_after_a_phase_and_resume_runs_the_rest(tmp_path, stubbed_driver):
    """--until libraries trains the libraries alone; --resume then runs the figures and the
    transfers, and not the libraries again."""
    from sfjax import run

    events, out = stubbed_driver, str(tmp_path / "p")
    assert run.main(["protocol", "--preset", "tiny", "--out", out, "--no-progress", "--until", "libraries"]) == 0
    assert events == ["libraries"]
    assert list(json.loads((tmp_path / "p" / "protocol.json").read_text())["phases"]) == ["libraries"]
    assert run.main(["protocol", "--preset", "tiny", "--out", out, "--no-progress", "--resume"]) == 0
    assert events == PHASE_NAMES
    with pytest.raises(ValueError, match="no protocol phase"):
        protocol.run_protocol("tiny", tmp_path / "q", reacher.ENV, until="training")
    for phase in protocol.PHASES:  # cli.py names the phases itself (it imports the protocol lazily)
        assert run.build_parser().parse_args(["protocol", "--until", phase]).until == phase


def test_the_command_line_offers_the_protocols_own_presets_and_phases():
    """cli.py spells the phases out (importing the protocol would slow every --help): they must stay
    those the protocol runs; the presets come from the one table, config.PRESETS."""
    import argparse

    from sfjax import run

    commands = next(a for a in run.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    choices = {a.dest: a.choices for a in commands.choices["protocol"]._actions}
    assert list(choices["preset"]) == list(config.PRESETS)
    assert list(choices["until"]) == list(protocol.PHASES)


def test_provenance_names_a_script_as_it_was_run():
    """An experiment's sys.argv is recorded as ``python SCRIPT ...``, the CLI's arguments as ``python -m sfjax.run ...``."""
    assert metrics.command_line(["experiments/w_study.py", "--library", "a b"]) == "python experiments/w_study.py --library 'a b'"
    assert metrics.command_line(["library", "--d", "8"]) == "python -m sfjax.run library --d 8"


def test_transfer_command_equivalents_name_the_library_as_the_protocol_was_told():
    """REPORT's command for a transfer is a valid transfer command on the folder the protocol wrote
    the library to, relative when --out was (not the absolute path the library was loaded from)."""
    from sfjax import run

    out = pathlib.Path("runs") / "p"
    args = protocol.transfer_args(config.PRESETS["paper"], out, "speed", 8)
    parsed = run.build_parser().parse_args(args)
    assert (parsed.family, pathlib.Path(parsed.library), parsed.finetune) == ("speed", out / "library-d8", True)
    assert "--library runs/p/library-d8 " in metrics.command_line(args)


def test_source_digest_changes_with_the_code_alone(tmp_path):
    """Provenance's digest of the sources: another file's contents or name change it, files that
    are not Python sources do not."""
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    first = metrics.source_digest(tmp_path)
    (tmp_path / "notes.txt").write_text("not code")
    assert metrics.source_digest(tmp_path) == first
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert metrics.source_digest(tmp_path) != first
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    assert metrics.source_digest(tmp_path) == first
    (tmp_path / "sub" / "b.py").rename(tmp_path / "sub" / "c.py")
    assert metrics.source_digest(tmp_path) != first


def test_provenance_names_the_code_the_process_started_with(monkeypatch):
    """Sources edited (or committed) while a long run goes on leave its metrics' provenance and its
    checkpoints naming the code it imported."""
    started = metrics.running_code()
    monkeypatch.setattr(metrics, "source_digest", lambda *args: "edited000000")
    monkeypatch.setattr(metrics, "commit", lambda: "later")
    assert {key: metrics.provenance(["library"], {})[key] for key in started} == started


def test_compare_runs_flags_intervals_that_do_not_overlap(tmp_path, capsys):
    """experiments/compare_runs.py: a pair overlaps when the means differ by at most the sum of the half-widths."""
    import runpy

    compare = runpy.run_path(str(pathlib.Path(__file__).parents[1] / "experiments" / "compare_runs.py"))
    for name, values in (("a", {"x": "1.0 ± 0.5", "y": "1.0 ± 0.1", "n": "3000 (95% of final)"}),
                         ("b", {"x": "1.9 ± 0.5", "y": "1.5 ± 0.1"})):
        (tmp_path / name).mkdir()
        files.write_json(tmp_path / name / "summary.json", values)
    compare["main"](tmp_path / "a", tmp_path / "b")
    out = capsys.readouterr().out
    assert "| x | 1 ± 0.5 | 1.9 ± 0.5 | yes |" in out and "| y | 1 ± 0.1 | 1.5 ± 0.1 | **no** |" in out
    assert "1 of 2 pairs overlap" in out
