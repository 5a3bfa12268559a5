"""Run folders: only what a command made is removed, one writer at a time, outputs written whole."""

import errno
import os
import subprocess
import sys
import textwrap

import pytest

from sfjax import run
from sfjax.config import AgentId
from sfjax.storage import files, layout, locks, metrics, rundir


def test_protocol_force_removes_only_what_the_protocol_writes(tmp_path, capsys):
    """--force in a folder shared with other runs deletes the protocol's own outputs and names them."""
    out = tmp_path / "runs"
    (out / "library-d32").mkdir(parents=True)
    (out / "transfer-goal-d32-finetune").mkdir()
    (out / "REPORT.md").write_text("old report")
    keep = [out / "my-notes.txt", out / "transfer-goal-d32" / "metrics.json", out / "library-d16" / "x"]
    for path in keep:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("precious")
    from sfjax.phases.protocol import OUTPUTS

    removed = rundir.claim(out, "protocol", {"preset": "tiny"}, force=True, resume=False, owned=OUTPUTS)
    assert sorted(p.name for p in removed) == ["REPORT.md", "library-d32", "transfer-goal-d32-finetune"]
    assert all(path.read_text() == "precious" for path in keep)
    assert files.read_json(out / layout.MARKER) == {"command": "protocol", "settings": {"preset": "tiny"}}


def test_cli_force_says_what_it_removed_and_keeps_the_rest(tmp_path, capsys, monkeypatch):
    from sfjax.phases import protocol

    monkeypatch.setattr(protocol, "run_protocol", lambda *a, **k: None)
    (tmp_path / "library-d8").mkdir()
    (tmp_path / "unrelated.csv").write_text("keep")
    assert run.main(["protocol", "--preset", "tiny", "--out", str(tmp_path), "--force", "--no-progress"]) == 0
    assert "--force removed from" in capsys.readouterr().err
    assert not (tmp_path / "library-d8").exists() and (tmp_path / "unrelated.csv").read_text() == "keep"


@pytest.mark.parametrize("found, message", [
    ({}, "nothing to resume: .* is empty; drop --resume"),
    ({"library-d32/metrics.json": "{}"}, "holds no protocol run"),
    ({layout.MARKER: {"command": "library", "settings": {}}}, "holds a library run, not a protocol run"),
    ({layout.MARKER: {"command": "protocol", "settings": {"preset": "quick"}}},
     "other settings \\(preset: was 'quick', now 'tiny'\\)"),
])
def test_resume_refuses_a_folder_another_command_or_config_or_nothing_wrote(tmp_path, found, message):
    for name, text in found.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        files.write_json(tmp_path / name, text) if isinstance(text, dict) else (tmp_path / name).write_text(text)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(rundir.RunDirError, match=message):
        rundir.claim(tmp_path, "protocol", {"preset": "tiny"}, force=False, resume=True)
    locks.unlock(tmp_path)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file() and p.name != locks.LOCK} == before


def test_resume_of_a_folder_that_does_not_exist_creates_nothing(tmp_path, capsys):
    assert run.main(["library", "--out", str(tmp_path / "none"), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "nothing to resume" in err and "does not exist; drop --resume" in err
    assert not (tmp_path / "none").exists()


def test_library_resume_with_another_config_names_the_field_before_compiling(tmp_path, capsys, monkeypatch):
    """The finished run stays whole (its state/ gone, as in the defect's report), and nothing trains."""
    import types

    import numpy as np

    from sfjax.api import _library

    trained = []
    zeros = np.zeros((1, 1, 5))
    by_agent = {AgentId("representation"): metrics.AgentMetrics(zeros, zeros, zeros, zeros, zeros, np.ones(1),
                                                                metrics.Timing(1.0, 1.0, 1.0))}
    monkeypatch.setattr(_library, "run_library", lambda *a, **k: trained.append(k))
    from sfjax import tasks
    from sfjax.envs import reacher

    monkeypatch.setattr(_library, "load_library", lambda path, env: types.SimpleNamespace(
        metrics=by_agent, seeds=1, path=path / "library", tasks=tasks.named_family("library", env).tasks, env=reacher.ENV))
    flags = ["library", "--agents", "representation", "--out", str(tmp_path), "--no-video"]
    assert run.main(flags + ["--set", "hidden=64"]) == 0
    (tmp_path / "library-d32" / "metrics.json").write_text("finished")
    assert run.main(flags + ["--set", "hidden=128", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "started with other settings (config.hidden: was 64, now 128)" in err and "--force" in err
    assert "started by `python -m sfjax.run library --agents representation" in err and "--set hidden=64`" in err
    assert (tmp_path / "library-d32" / "metrics.json").read_text() == "finished" and len(trained) == 1


def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path):
    """The first process holds the folder's lock; a second claim exits 2 naming its pid. Once the
    holder is dead its lock is free (the kernel drops it), and the folder can be taken."""
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from sfjax.storage import files, locks, rundir
        rundir.claim(__import__("pathlib").Path({str(tmp_path)!r}), "library", {{}}, False, False)
        print("held", flush=True)
        time.sleep(600)""")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(rundir.RunDirError, match=f"in use by process {holder.pid}"):
            rundir.claim(tmp_path, "library", {}, force=True, resume=False)
        assert (tmp_path / layout.MARKER).exists()  # --force deleted nothing under the holder
    finally:
        holder.kill()
        holder.wait()
    rundir.claim(tmp_path, "library", {}, force=False, resume=True)  # the stale lock is taken over
    assert (tmp_path / locks.LOCK).read_text() == str(os.getpid())
    locks.unlock(tmp_path)


def test_a_failed_write_leaves_the_previous_file_and_folder_whole(tmp_path):
    path, folder = tmp_path / "metrics.json", tmp_path / "library"
    path.write_text("old")
    folder.mkdir()
    (folder / "params").write_text("old params")
    for target in (path, folder):
        with pytest.raises(OSError):
            with files.replaced(target) as tmp:
                if target is folder:
                    tmp.mkdir()
                (tmp / "params" if target is folder else tmp).write_text("half")
                tmp.with_name(tmp.name + ".writer-tmp").write_text("a writer's own temporary file")
                raise OSError(errno.ENOSPC, "No space left on device")
    assert path.read_text() == "old" and (folder / "params").read_text() == "old params"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["library", "metrics.json"]  # no partial left
    files.write_json(path, {"new": 1})
    with files.replaced(folder) as tmp:
        tmp.mkdir()
        (tmp / "params").write_text("new params")
    assert files.read_json(path) == {"new": 1} and (folder / "params").read_text() == "new params"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["library", "metrics.json"]


def test_write_failures_are_named_from_os_errors_and_tensorstore_texts():
    assert files.write_failure(OSError(errno.EROFS, "ro")) == "read-only file system"
    wrapped = ValueError("RESOURCE_EXHAUSTED: Failed to write 1514555 bytes to file 8: No space left on device "
                         "[os_error_code='28']")
    try:
        try:
            raise wrapped
        except ValueError as err:
            raise RuntimeError("orbax") from err
    except RuntimeError as outer:
        assert files.write_failure(outer) == "no space left on the device"
    assert files.write_failure(ValueError("shapes differ")) is None


def test_provenance_names_the_cpus_and_a_resume_on_others_warns(monkeypatch, capsys):
    from sfjax.loop import driver

    host = metrics.host()
    assert host["cpus"] >= 1 and host["cpu_model"]
    written = {"code": {"source": "abc", "commit": "c1"}, "host": host}
    assert driver._resumed(1500, written) == {"step": 1500, "written_by": {"source": "abc", "commit": "c1", **host}}
    assert capsys.readouterr().err == ""
    driver._resumed(1500, {**written, "host": {**host, "cpus": host["cpus"] + 1}})
    assert "will not equal an uninterrupted one bit for bit" in capsys.readouterr().err


def test_the_api_takes_force_and_resume_as_the_command_line_does(tmp_path, monkeypatch):
    from sfjax import api
    from sfjax.api import _library

    monkeypatch.setattr(_library, "run_library", lambda *a, **k: None)
    monkeypatch.setattr(_library, "load_library", lambda path, env: path)
    assert api.train_library(["representation"], seeds=1, steps=200, out=tmp_path, video=False) == tmp_path / "library-d32"
    with pytest.raises(ValueError, match="exists; pass --resume to continue it or --force"):
        api.train_library(["representation"], seeds=1, steps=200, out=tmp_path, video=False)
    with pytest.raises(ValueError, match="other settings \\(seeds: was 1, now 2\\)"):
        api.train_library(["representation"], seeds=2, steps=200, out=tmp_path, resume=True, video=False)
    api.train_library(["representation"], seeds=1, steps=200, out=tmp_path, resume=True, video=False)
    api.train_library(["representation"], seeds=2, steps=200, out=tmp_path, force=True, video=False)


def test_drop_state_removes_a_finished_runs_state_and_the_summary_names_a_kept_one(tmp_path, monkeypatch):
    from sfjax import api
    from sfjax.api import _library
    from sfjax.cli import commands

    def trained(cfg, names, seeds, run_dir, env, **kwargs):  # what a run leaves: its state and its library
        (run_dir / layout.STATE / "1").mkdir(parents=True)
        (run_dir / layout.STATE / "1" / "x").write_bytes(b"0" * 2**20)
        (run_dir / layout.LIBRARY).mkdir()

    monkeypatch.setattr(_library, "run_library", trained)
    monkeypatch.setattr(_library, "load_library", lambda path, env: path)
    kept = api.train_library(["representation"], seeds=1, steps=200, out=tmp_path / "a", video=False)
    assert rundir.state_bytes(kept) == 2**20 and "its state/ (1 MiB) is kept for --resume" in commands.state_note(kept)
    dropped = api.train_library(["representation"], seeds=1, steps=200, out=tmp_path / "b", video=False, drop_state=True)
    assert not (dropped / layout.STATE).exists() and (dropped / layout.LIBRARY).is_dir()
    assert commands.state_note(dropped) == ""
    # a finished run without its state stands as it is: a resume would train it again from zero
    with pytest.raises(ValueError, match="no checkpoint in state/"):
        api.train_library(["representation"], seeds=1, steps=200, out=tmp_path / "b", video=False, resume=True)
