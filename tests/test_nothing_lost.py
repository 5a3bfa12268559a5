"""A finished run is never lost and never reported with other numbers: runs inside runs are locked,
a resume with nothing to resume refuses, a transfer is bound to its library, files read back are
checked against their digests."""

import json
import shutil
import subprocess
import sys
import textwrap
import time

import pytest

from sfjax import run
from sfjax.storage import files, layout, locks, metrics, rundir
from sfjax.phases import report

PAPER = rundir.pathlib.Path(__file__).parents[1] / "results" / "protocol-paper"


@pytest.fixture
def holder(child_env):
    """holder(folder): a child process that holds folder's run lock until the test ends."""
    children = []

    def hold(folder):
        code = textwrap.dedent(f"""
            import sys
            from sfjax.storage import files, locks, rundir
            locks.lock({str(folder)!r})
            print("held", flush=True)
            sys.stdin.read()
        """)
        child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 env=child_env, text=True)
        children.append(child)
        assert child.stdout.readline().strip() == "held"
        return child

    yield hold
    for child in children:
        child.stdin.close()
        child.wait(timeout=60)


def test_a_run_inside_a_folder_another_process_writes_is_refused(tmp_path, holder):
    """The protocol holds OUT: a library, transfer or second protocol there is refused; and a
    protocol is refused where a run inside its --out is being written."""
    out = tmp_path / "protocol"
    holder(out)
    for folder in (out / "library-d32", out / "transfer-goal-d32-finetune"):
        with pytest.raises(rundir.RunDirError, match="lies inside .*which process"):
            locks.lock(folder)
        assert rundir.pathlib.Path(folder).absolute() not in locks._held
    inner = tmp_path / "other" / "library-d8"
    holder(inner)
    with pytest.raises(rundir.RunDirError, match="holds .*library-d8, which process"):
        rundir.claim(tmp_path / "other", "protocol", {"preset": "tiny"}, force=True, resume=False)
    assert inner.exists() and (tmp_path / "other").absolute() not in locks._held


def test_the_cli_refuses_a_library_inside_a_running_protocol_before_touching_it(tmp_path, holder, capsys):
    out = tmp_path / "protocol"
    finished = out / "library-d32" / "metrics.json"
    finished.parent.mkdir(parents=True)
    finished.write_text("the protocol's library")
    holder(out)
    code = run.main(["library", "--preset", "tiny", "--out", str(out), "--force", "--no-progress", "--no-video"])
    assert code == 2 and "lies inside" in capsys.readouterr().err
    assert finished.read_text() == "the protocol's library"


def test_a_process_holds_its_own_folders_nested(tmp_path):
    """A protocol's phases lock their folders inside the --out the same process holds."""
    locks.lock(tmp_path / "protocol")
    locks.writing(tmp_path / "protocol" / "library-d32")
    assert (tmp_path / "protocol" / "library-d32").absolute() in locks._held
    for folder in (tmp_path / "protocol" / "library-d32", tmp_path / "protocol"):
        locks.unlock(folder)


def test_a_run_folder_removed_mid_run_is_not_written_again(tmp_path):
    folder = tmp_path / "library-d32"
    rundir.claim(folder, "library", {}, force=False, resume=False)
    shutil.rmtree(folder)
    with pytest.raises(rundir.RunDirError, match="removed or replaced while this run wrote it"):
        files.write_json(folder / "metrics.json", {"x": 1})
    with pytest.raises(rundir.RunDirError, match="removed or replaced"):
        locks.writing(folder)
    assert not folder.exists()
    locks.unlock(folder)


def test_resume_without_a_checkpoint_beside_a_finished_library_refuses(library_reference, tmp_path, library_cmd,
                                                                         capsys):
    """state/ deleted to save space: --resume would train again from zero over the finished library."""
    out = tmp_path / "runs"
    shutil.copytree(library_reference, out, ignore=shutil.ignore_patterns(".lock"))
    shutil.rmtree(out / "library-d32" / "state")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert run.main(library_cmd[3:] + ["--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "nothing to resume" in err and "no checkpoint in state/" in err and "--force" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != locks.LOCK} == before


def test_a_resumed_transfer_refuses_a_library_trained_again(tmp_path, monkeypatch, capsys):
    """The transfer's run.json binds it to its library's digest: after the library changed, --resume
    would keep the old library's w' and measure the new library's skills."""
    from sfjax.phases import transfer

    monkeypatch.setattr(transfer, "run_transfer", lambda *a, **k: pytest.fail("trained"))
    library = tmp_path / "library-d8"
    shutil.copytree(PAPER / "library-d8", library)
    args = ["transfer", "--family", "goal", "--library", str(library), "--out", str(tmp_path), "--no-progress", "--no-video"]
    folder = tmp_path / "transfer-goal-d8"
    rundir.claim(folder, "transfer", {}, force=False, resume=False)  # the folder as the first run left it
    locks.unlock(folder)
    settings = {"library": str(library.absolute()), "library_digest": "0123abcd", "tasks": "goal", "steps": 5000,
                "finetune": False, "w_fit": "adam", "w_lr": None, "overrides": {}}
    files.write_json(folder / layout.MARKER, {"command": "transfer", "settings": settings})
    assert run.main(args + ["--resume"]) == 2
    assert "is not the one" in capsys.readouterr().err


def flip_digit(path):
    """One digit of a JSON file changed in place (as a flipped bit in a number would)."""
    text = path.read_text()
    at = next(i for i in range(len(text) // 2, len(text)) if text[i] in "123456789")
    path.write_text(text[:at] + str(int(text[at]) - 1) + text[at + 1:])


@pytest.mark.parametrize("name", ["library-d32/metrics.json", "library-d8/figures/figures.json",
                                  "transfer-speed-d32-finetune/metrics.json"])
def test_a_report_refuses_a_changed_number_in_the_files_it_reads(tmp_path, name):
    root = tmp_path / "protocol"
    shutil.copytree(PAPER, root, ignore=shutil.ignore_patterns("library", "*.png"))
    report.claims(root)  # intact: reads
    flip_digit(root / name)
    with pytest.raises(files.DamagedFile, match=f"{name.split('/')[-1]} is damaged: its contents do not match"):
        report.claims(root)


@pytest.mark.parametrize("text, message", [("{\"a\": 1", "not valid JSON"), ("{\"a\": 1}", "has no digest"),
                                           ("[1, 2]", "has no digest"), (None, "cannot read .*No such file")])
def test_a_json_file_read_back_is_refused_in_one_line(tmp_path, text, message):
    if text is not None:
        (tmp_path / "metrics.json").write_text(text)
    with pytest.raises(files.DamagedFile, match=message):
        metrics.read_metrics(tmp_path / "metrics.json")


def test_the_migration_gives_old_files_a_digest_and_changes_no_value(tmp_path):
    old = {"provenance": {"commit": "abc"}, "plain": {"x": [[1.5, 2.25]]}}
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "run.json").write_text(json.dumps(old))
    (tmp_path / "sweep-phases.json").write_text(json.dumps(["library"]))
    subprocess.run([sys.executable, "experiments/migrate_results.py", str(tmp_path)], check=True,
                   cwd=PAPER.parents[1], capture_output=True)
    assert files.read_json(tmp_path / "a" / "run.json") == old
    assert files.read_json(tmp_path / "sweep-phases.json") == {"done": ["library"]}


def test_a_flipped_bit_in_a_checkpoints_meta_falls_back_to_the_one_before(tmp_path, capsys):
    """Damaged meta reads as another run's settings: it is told apart by the digest saved beside it."""
    import numpy as np

    from sfjax.storage import checkpoints

    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 12})
    for chunk in (1, 2):
        ckpt.save(chunk, {"w": np.full(3, float(chunk))}, {"m": np.zeros(3)})
    ckpt.close()
    meta = tmp_path / "s" / "2" / "meta" / "metadata"
    meta.write_text(meta.read_text().replace("12", "13"))  # 0x32 -> 0x33: one bit
    again = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 12})
    chunk, state, _, _ = again.restore_latest({"w": np.zeros(3)}, {"m": np.zeros(3)})
    assert chunk == 1 and state["w"].tolist() == [1.0] * 3
    assert "its meta does not match the digest" in capsys.readouterr().err
    other = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 5})  # a real mismatch stays a refusal
    with pytest.raises(checkpoints.CheckpointError, match="incompatible run .*run.json records them"):
        other.restore_latest({"w": np.zeros(3)}, {"m": np.zeros(3)})


def test_resuming_a_finished_run_keeps_its_timing(library_reference, tmp_path, library_cmd):
    """--resume of a finished run trains nothing and rewrites metrics.json: with the run's own
    timing (the checkpoint keeps it), not the resume's zero seconds."""
    out = tmp_path / "runs"
    shutil.copytree(library_reference, out, ignore=shutil.ignore_patterns(".lock"))
    timing = lambda: {k: files.read_json(out / "library-d32" / "metrics.json")["representation"][k]
                      for k in ("wall_s", "first_chunk_s", "agent_steps_per_s")}
    before = timing()
    assert before["wall_s"] > 0 and before["first_chunk_s"] > 0
    assert run.main(library_cmd[3:] + ["--out", str(out), "--resume"]) == 0
    assert timing() == before


def test_a_resume_that_falls_back_from_a_damaged_checkpoint_says_so_in_a_few_lines(library_reference, tmp_path,
                                                                                  library_cmd, child_env):
    """The fallback's warning and the run's summary, not thousands of lines of orbax's coroutines."""
    out = tmp_path / "runs"
    shutil.copytree(library_reference, out, ignore=shutil.ignore_patterns(".lock"))
    state = out / "library-d32" / "state"
    last = max(int(p.name) for p in state.iterdir() if p.name.isdigit())
    data = max((state / str(last) / "state").rglob("d/*"), key=lambda p: p.stat().st_size)
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])  # truncated, as a full disk leaves it
    done = subprocess.run(library_cmd + ["--out", str(out), "--resume"], env=child_env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"checkpoint {state}/{last} is" in done.stderr and "Exception ignored" not in done.stderr
    assert len(done.stderr.splitlines()) < 10, done.stderr[-2000:]


def test_a_wrong_library_folder_is_named_for_what_it_is(tmp_path, holder):
    from sfjax.envs import reacher
    from sfjax.storage import stored

    cases = [(PAPER / "library-d8" / "library", "is a stored checkpoint itself; pass the run folder that holds it"),
             (PAPER, f"is a protocol's folder; pass one of its libraries, say {PAPER / 'library-d32'}")]
    training = tmp_path / "library-d32"
    (training / "state").mkdir(parents=True)
    holder(training)
    cases.append((training, "is being trained now, by process"))
    for folder, message in cases:
        with pytest.raises(stored.LibraryError, match=message):
            stored.run_library(folder, reacher.ENV)
    link = tmp_path / "out"
    link.symlink_to(tmp_path / "gone")
    with pytest.raises(rundir.RunDirError, match="symbolic link to .*gone, which does not exist"):
        locks.lock(link)


@pytest.mark.parametrize("name", ["protocol.json", layout.MARKER])
def test_a_protocol_resumed_over_invalid_json_stops_in_one_line(tmp_path, name, capsys):
    from sfjax.envs import arm_models, reacher

    rundir.claim(tmp_path, "protocol", {"preset": "tiny", "arm": arm_models.settings(reacher.ENV.arm)}, force=False,
                 resume=False)
    locks.unlock(tmp_path)
    (tmp_path / name).write_text('{"preset": "tiny", "pha')
    assert run.main(["protocol", "--preset", "tiny", "--out", str(tmp_path), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{name} is damaged: not valid JSON" in err[0]


def test_a_signal_ending_the_process_leaves_no_half_written_file(tmp_path):
    """What a signal runs before os._exit (which skips finally blocks) removes the writes in flight."""
    from sfjax.storage import signals

    with pytest.raises(SystemExit):
        with files.replaced(tmp_path / "show.gif") as tmp:
            tmp.write_text("half a GIF")
            for callback in signals._at_exit:
                callback()
            raise SystemExit(130)  # where os._exit would end it
    assert not list(tmp_path.iterdir())


def test_what_a_failed_writes_threads_make_after_the_failure_goes_as_the_process_ends(tmp_path):
    """A writer's threads may still make files beside the temporary once its write has failed (a
    full disk: orbax raises while tensorstore's writes are in flight): what they make within
    FAILED_SETTLE_S goes before the error reaches the caller, what they make later as the process
    ends (``files._remove_failed``, at exit and before a signal ends it)."""
    import errno
    import threading

    def late(tmp, after_s):  # as tensorstore's threads do, after the write failed
        time.sleep(after_s)
        (tmp.parent / f"{tmp.name}.orbax-checkpoint-tmp" / "ocdbt.process_0").mkdir(parents=True)

    for after_s in (0.05, files.FAILED_SETTLE_S + 2.0):
        with pytest.raises(OSError):
            with files.replaced(tmp_path / "library") as tmp:
                writer = threading.Thread(target=late, args=(tmp, after_s))
                writer.start()
                raise OSError(errno.ENOSPC, "No space left on device")
        writer.join()
        if after_s < files.FAILED_SETTLE_S:  # removed before the error went on
            assert not list(tmp_path.iterdir())
        else:
            assert [p.name for p in tmp_path.iterdir()] == [".library.partial.orbax-checkpoint-tmp"]
            files._remove_failed()
            assert not list(tmp_path.iterdir())


def test_ctrl_c_while_jax_loads_is_one_line(tmp_path, child_env):
    import signal
    import time

    child = subprocess.Popen([sys.executable, "-m", "sfjax.run", "library", "--preset", "tiny", "--out", str(tmp_path),
                              "--no-progress"], env=child_env, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)  # the interpreter is up; JAX, flax and orbax take seconds more
    child.send_signal(signal.SIGINT)
    err = child.communicate(timeout=300)[1]
    assert child.returncode == 130 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "--resume" not in err  # nothing was started to resume


def test_one_process_may_force_its_own_nested_folders_again(tmp_path):
    """The Python API run twice with force=True: the first run's phase folders, locked by this
    process and removed by the second claim, are written again without a 'removed' refusal."""
    out = tmp_path / "sweep"
    rundir.claim(out, "sweep", {}, force=False, resume=False)
    locks.writing(out / "cell")
    files.write_json(out / "cell" / "metrics.json", {"x": 1})
    locks.unlock(out)
    assert not [f for f in locks._held if out.absolute() in f.parents or f == out.absolute()]
    rundir.claim(out, "sweep", {}, force=True, resume=False)
    locks.writing(out / "cell")
    files.write_json(out / "cell" / "metrics.json", {"x": 2})
    assert files.read_json(out / "cell" / "metrics.json") == {"x": 2}
    locks.unlock(out)


def test_a_library_writes_its_final_returns_and_the_cli_tells_its_version(library_reference, capsys):
    """Issue 62's outputs: final_returns.csv beside a library's metrics, as a transfer's, and --version."""
    from importlib import metadata

    rows = (library_reference / "library-d32" / "final_returns.csv").read_text().splitlines()
    m = metrics.read_metrics(library_reference / "library-d32" / "metrics.json")
    (agent, got), = m.items()
    mine = [r.split(",") for r in rows[1:] if r.startswith(f"{agent.name},")]
    assert [r[1] for r in mine] == [f"library{i}" for i in range(5)] + ["all"]
    assert float(mine[-1][2]) == pytest.approx(got.final_return.mean(), abs=1e-3)
    with pytest.raises(SystemExit) as stop:
        run.main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"sfjax {metadata.version('sfjax')}"
    script = rundir.pathlib.Path(sys.executable).parent / "sfjax"  # the console script the install put there
    done = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == f"sfjax {metadata.version('sfjax')}"
