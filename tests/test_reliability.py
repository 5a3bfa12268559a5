"""Resume after SIGKILL, checkpoint integrity, numerical health, existing run folders."""

import json
import pathlib
import signal
import subprocess
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax import run
from sfjax.envs import reacher
from sfjax.loop.driver import check_finite, NumericalError
from sfjax.loop.phase import ChunkMetrics
from sfjax.config import AgentId
from sfjax.storage import checkpoints, metrics, stored


def library_result(out):
    recorded = metrics.read_metrics(out / "library-d32" / "metrics.json")[AgentId("representation")]
    return recorded, stored.load_library(out / "library-d32" / "library", reacher.ENV).params


def assert_same_run(out, ref, keys=("episode_return", "eval_return", "losses")):
    """The library runs under out and ref have equal metrics and parameters, bit for bit."""
    (m_out, p_out), (m_ref, p_ref) = library_result(out), library_result(ref)
    for key in keys:
        np.testing.assert_array_equal(getattr(m_out, key), getattr(m_ref, key))
    for a, b in zip(jax.tree.leaves(p_out), jax.tree.leaves(p_ref)):
        np.testing.assert_array_equal(a, b)
    return m_out


@pytest.mark.slow
def test_resumed_run_equals_uninterrupted_run_bit_for_bit(tmp_path, library_cmd, library_reference, child_env,
                                                          killed_once):
    """The killed run's first chunk ran in another process than the reference's, so equality is
    also determinism across processes for the same config and seed."""
    ref, killed = library_reference, tmp_path / "killed"
    killed_once(library_cmd + ["--out", str(killed)], killed / "library-d32" / "state" / "1", deadline_s=300)
    assert not (killed / "library-d32" / "library").exists()
    subprocess.run(library_cmd + ["--out", str(killed), "--resume"], check=True, env=child_env, capture_output=True)
    assert_same_run(killed, ref, ("episode_return", "eval_return", "losses", "random_return"))


def small_state():
    return {"w": jnp.arange(6.0).reshape(2, 3), "step": jnp.array(4, jnp.int32)}


def test_checkpoint_from_an_incompatible_run_names_the_mismatch(tmp_path):
    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", {"config": {"d": 32}, "seeds": 2})
    ckpt.save(1, small_state(), {"m": np.zeros(3)})
    ckpt.close()
    other = checkpoints.RunCheckpoints(tmp_path / "s", {"config": {"d": 8}, "seeds": 2})
    with pytest.raises(checkpoints.CheckpointError, match="incompatible.*config"):
        other.restore(1, small_state(), {"m": np.zeros(3)})
    same = checkpoints.RunCheckpoints(tmp_path / "s", {"config": {"d": 32}, "seeds": 2})
    state, m, _ = same.restore(1, small_state(), {"m": np.zeros(3)})
    np.testing.assert_array_equal(state["w"], small_state()["w"])


def test_a_checkpoint_holds_the_state_as_saved_while_the_next_chunk_overwrites_it(tmp_path):
    """The save writes in the background while training goes on: the next chunk donates the
    state's buffers and the runner fills in the metrics array in place."""
    big = {"w": jnp.arange(4_000_000.0).reshape(2, -1), "step": jnp.array(4, jnp.int32)}  # a write that takes a while
    expect = jax.tree.map(np.array, big)
    history = {"m": np.arange(3.0)}
    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    ckpt.save(1, big, history)
    overwrite = jax.jit(lambda s: jax.tree.map(lambda x: x * 0 - 1, s), donate_argnums=0)
    jax.block_until_ready(overwrite(big))
    history["m"][:] = -1
    ckpt.close()
    state, m, _ = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1}).restore(1, small_state() | {"w": expect["w"]},
                                                                                {"m": np.zeros(3)})
    for key in expect:
        np.testing.assert_array_equal(state[key], expect[key])
    np.testing.assert_array_equal(m["m"], np.arange(3.0))


def test_corrupted_checkpoint_is_an_error_not_a_restart(tmp_path):
    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    ckpt.save(1, small_state(), {"m": np.zeros(3)})
    ckpt.close()
    for path in (tmp_path / "s" / "1" / "state").rglob("*"):
        if path.is_file():
            path.write_bytes(b"garbage")
    again = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    assert again.latest_chunk() == 1
    with pytest.raises(checkpoints.CheckpointError, match="partial or corrupt"):
        again.restore(1, small_state(), {"m": np.zeros(3)})


def test_non_finite_values_name_step_seed_and_variant():
    losses = np.zeros((2, 3, 4, 3), np.float32)
    metrics = ChunkMetrics(np.zeros((2, 3, 4)), np.zeros((2, 3, 4)), losses, np.zeros((2, 3, 2, 5)))
    params = {"w": np.zeros((2, 3, 5, 8), np.float32)}
    check_finite(metrics, params, 1000, ["representation", "no-aux"])  # healthy: no error
    losses[1, 2, 0, 1] = np.nan
    with pytest.raises(NumericalError, match="loss by step 1000 in seed 2 of no-aux.*start again with --force"):
        check_finite(metrics, params, 1000, ["representation", "no-aux"])
    losses[:] = 0
    params["w"][0, 1, 3, 3] = np.inf
    with pytest.raises(NumericalError, match="parameter by step 1000 in seed 1 of representation"):
        check_finite(metrics, params, 1000, ["representation", "no-aux"])


def test_existing_run_folder_needs_resume_or_force(tmp_path, capsys):
    (tmp_path / "library-d32").mkdir()
    (tmp_path / "library-d32" / "keep.txt").write_text("precious")
    assert run.main(["library", "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert (tmp_path / "library-d32" / "keep.txt").read_text() == "precious"
    assert run.main(["library", "--out", str(tmp_path), "--resume", "--force"]) == 2


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert run.main(["library", "--out", str(blocker / "sub")]) == 2
    assert "cannot write in output folder" in capsys.readouterr().err


@pytest.mark.slow
def test_sigterm_stops_cleanly_wherever_it_lands(tmp_path, library_cmd, library_reference, child_env):
    """SIGTERM finishes and saves the chunk in flight. Whenever it lands (in a chunk, or between a
    save and the loop's next check of the stop flag): exit 130 with a complete newest checkpoint,
    or exit 0 if the run had already finished; either way --resume ends as an uninterrupted run."""
    killed, ref = tmp_path / "killed", library_reference
    child = subprocess.Popen(library_cmd + ["--out", str(killed)], env=child_env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    state = killed / "library-d32" / "state"
    deadline = time.time() + 300
    while not (state / "1").exists() and child.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=300)
    assert child.returncode in (0, 130), err
    if child.returncode == 130:
        assert "--resume" in err
        assert not (killed / "library-d32" / "library").exists()
        assert max(int(p.name) for p in state.iterdir() if p.name.isdigit()) >= 1
        subprocess.run(library_cmd + ["--out", str(killed), "--resume"], check=True, env=child_env,
                       capture_output=True)
    assert_same_run(killed, ref)


def random_state(seed=0):
    """Arrays of random bits, which no compressor shrinks: a flipped bit lands in the data."""
    rng = np.random.default_rng(seed)
    return {"w": jnp.asarray(rng.standard_normal((4, 256), np.float32)), "step": jnp.array(4, jnp.int32)}


def flip_bit(path, at):
    data = bytearray(path.read_bytes())
    data[at % len(data)] ^= 1 << (at % 8)
    path.write_bytes(bytes(data))


def test_no_flipped_bit_in_a_checkpoint_is_restored_as_data(tmp_path):
    """Bits flipped across every file of a checkpoint: each restore is refused as damaged, or gives
    back exactly what was saved (a flip that misses the data). Never other numbers."""
    import shutil

    good = tmp_path / "good"
    ckpt = checkpoints.RunCheckpoints(good, {"seeds": 1})
    ckpt.save(1, random_state(), {"m": np.arange(3.0)})
    ckpt.close()
    refused = []
    files = sorted(p.relative_to(good) for p in (good / "1").rglob("*") if p.is_file())
    for n, rel in enumerate(files):
        for at in (17 + n, 1001 + 7 * n, 2003 + 13 * n):
            bad = tmp_path / f"bad-{n}-{at}"
            shutil.copytree(good, bad)
            flip_bit(bad / rel, at)
            try:
                state, m, _ = checkpoints.RunCheckpoints(bad, {"seeds": 1}).restore(1, random_state(1), {"m": np.zeros(3)})
            except checkpoints.CheckpointError as err:
                refused.append(str(err))
            else:
                np.testing.assert_array_equal(state["w"], random_state()["w"], err_msg=f"{rel} at {at}")
                np.testing.assert_array_equal(m["m"], np.arange(3.0), err_msg=f"{rel} at {at}")
            shutil.rmtree(bad)
    assert any("does not match the digest" in err for err in refused)  # flips that orbax itself read as data


def test_a_damaged_checkpoint_falls_back_to_the_one_before_with_a_warning(tmp_path, capsys):
    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    ckpt.save(1, random_state(1), {"m": np.zeros(3)})
    ckpt.save(2, random_state(2), {"m": np.ones(3)})
    ckpt.close()
    data = max((tmp_path / "s" / "2" / "state").rglob("d/*"), key=lambda p: p.stat().st_size)
    flip_bit(data, len(data.read_bytes()) // 2)
    again = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    chunk, state, m, _ = again.restore_latest(random_state(), {"m": np.zeros(3)})
    assert chunk == 1
    np.testing.assert_array_equal(state["w"], random_state(1)["w"])
    assert f"checkpoint {tmp_path / 's'}/2 is " in capsys.readouterr().err
    assert (tmp_path / "s" / "damaged-2").is_dir() and again.latest_chunk() == 1
    again.save(2, random_state(3), {"m": np.ones(3)})  # the run writes its chunk 2 again
    again.close()
    again = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    np.testing.assert_array_equal(again.restore_latest(random_state(), {"m": np.zeros(3)})[1]["w"], random_state(3)["w"])
    for chunk in ("1", "2"):
        flip_bit(max((tmp_path / "s" / chunk / "state").rglob("d/*"), key=lambda p: p.stat().st_size), 999)
    with pytest.raises(checkpoints.CheckpointError, match="every checkpoint .* is damaged.*--force"):
        again.restore_latest(random_state(), {"m": np.zeros(3)})


def test_a_checkpoint_of_other_code_is_refused_unless_any_code(tmp_path, monkeypatch):
    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1})
    monkeypatch.setattr(metrics, "running_code", lambda: {"source": "0123456789ab", "commit": "old"})
    ckpt.save(1, small_state(), {"m": np.zeros(3)})
    ckpt.close()
    monkeypatch.undo()
    with pytest.raises(checkpoints.CheckpointError, match="other code .*0123456789ab.*--resume-any-code"):
        checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1}).restore_latest(small_state(), {"m": np.zeros(3)})
    chunk, state, _, written = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1}, any_code=True).restore_latest(
        small_state(), {"m": np.zeros(3)})
    assert written["code"] == {"source": "0123456789ab", "commit": "old"} and written["host"] == metrics.host()


def test_an_incompatible_resume_names_the_nested_field(tmp_path):
    meta = lambda hidden: {"seeds": 2, "groups": [{"config": {"hidden": hidden, "d": 32}}]}
    ckpt = checkpoints.RunCheckpoints(tmp_path / "s", meta(64))
    ckpt.save(1, small_state(), {"m": np.zeros(3)})
    ckpt.close()
    with pytest.raises(checkpoints.CheckpointError, match=r"groups.*hidden: was 64, now 128\)"):
        checkpoints.RunCheckpoints(tmp_path / "s", meta(128)).restore_latest(small_state(), {"m": np.zeros(3)})


@pytest.fixture(scope="module")
def small_library(tmp_path_factory):
    """A library of one agent and one seed at its initial parameters, saved to disk."""
    from sfjax import config
    from sfjax.envs import reacher
    from sfjax.learning.agent import make_agent
    from sfjax.phases.library import library_tasks

    cfg = config.agent_configs(config.Config(hidden=16, aux_hidden=8), ["representation"])
    LIBRARY = library_tasks(reacher.ENV)
    params = make_agent(cfg["representation"], reacher.ENV, LIBRARY.tasks, len(LIBRARY.names)).init_params(
        jax.random.key(0))
    params = {"representation": jax.tree.map(lambda x: np.asarray(x)[None], params)}
    path = tmp_path_factory.mktemp("lib") / "library"
    stored.save(path, stored.Library(params, cfg, 1, LIBRARY.name, LIBRARY.tasks))
    return path, params


def test_no_flipped_bit_in_a_library_is_loaded_as_parameters(small_library, tmp_path):
    import shutil

    good, params = small_library
    files = sorted(p.relative_to(good) for p in good.rglob("*") if p.is_file())
    refused = []
    for n, rel in enumerate(files):
        for at in (29 + n, 517 + 11 * n):
            bad = tmp_path / f"bad-{n}-{at}"
            shutil.copytree(good, bad)
            flip_bit(bad / rel, at)
            try:
                loaded = stored.load_library(bad, reacher.ENV)
            except stored.LibraryError as err:
                assert "\n" not in str(err) and len(str(err)) < 600
                refused.append(str(err))
            else:
                for a, b in zip(jax.tree.leaves(loaded.params), jax.tree.leaves(params)):
                    np.testing.assert_array_equal(a, b, err_msg=f"{rel} at {at}")
            shutil.rmtree(bad)
    assert any("does not match the digest" in err for err in refused)  # flips that orbax itself read as data


def test_a_library_whose_meta_disagrees_with_its_parameters_is_refused(small_library, tmp_path, capsys):
    import shutil

    good, _ = small_library
    bad = tmp_path / "run" / "library"
    shutil.copytree(good, bad)
    meta = bad / "meta" / "metadata"
    meta.write_text(meta.read_text().replace('"d": 32', '"d": 8'))
    with pytest.raises(stored.LibraryError, match="damaged: its meta"):
        stored.load_library(bad, reacher.ENV)
    assert run.main(["transfer", "--family", "goal", "--library", str(bad.parent), "--out", str(tmp_path)]) == 2
    assert "damaged" in capsys.readouterr().err


@pytest.fixture
def small_disk(tmp_path):
    """small_disk(size_bytes) -> a folder on a tmpfs of that size, or None where mounting is not
    allowed (the tests then limit the child's file size instead); unmounted afterwards."""
    mounted = []

    def make(size):
        where = tmp_path / f"disk{len(mounted)}"
        where.mkdir()
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode:
            return None
        mounted.append(where)
        return where

    yield make
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def fill(disk, leave_bytes):
    import os

    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    with open(disk / "filler", "wb") as f:
        f.write(b"\0" * max(free - leave_bytes, 0))


def limited_file_size(limit):
    """preexec_fn of a child whose writes past ``limit`` bytes of one file fail (EFBIG)."""
    import resource

    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def tree_bytes(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock"}


@pytest.mark.slow
def test_a_full_disk_keeps_the_finished_run_whole_and_says_so_in_one_line(tmp_path, library_cmd, library_reference,
                                                                          child_env, small_disk):
    """--resume of a finished library rewrites its outputs; on a full disk every one of them fails
    to write. The run folder is left as it was (it once lost its library/ and kept 0-byte files)."""
    import shutil

    size = sum(p.stat().st_size for p in library_reference.rglob("*") if p.is_file())
    disk = small_disk(2 * size + 4 * 2**20)
    run_dir = (disk or tmp_path) / "run"
    shutil.copytree(library_reference, run_dir)
    before = tree_bytes(run_dir)
    if disk is not None:
        fill(disk, leave_bytes=64 * 1024)  # the lock and run.json fit, the outputs do not
    done = subprocess.run(library_cmd + ["--out", str(run_dir), "--resume"], env=child_env, capture_output=True,
                          text=True, preexec_fn=None if disk else limited_file_size(16 * 1024))
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "no space left" in done.stderr or "file too large" in done.stderr
    after = tree_bytes(run_dir)
    changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
    assert changed <= {pathlib.Path("library-d32") / "run.json"}, changed  # rewritten, same content
    assert json.loads(after[pathlib.Path("library-d32") / "run.json"]) == json.loads(before[pathlib.Path("library-d32") / "run.json"])


@pytest.mark.slow
def test_a_read_only_run_folder_is_refused_before_anything_runs(library_cmd, library_reference, child_env,
                                                                 small_disk):
    """--resume of a run on a read-only file system, and a new run there: one line, exit 2, before
    anything loads or trains (a resume once trained a chunk, then failed with tracebacks)."""
    import shutil

    size = sum(p.stat().st_size for p in library_reference.rglob("*") if p.is_file())
    disk = small_disk(2 * size + 2**20)
    if disk is None:
        pytest.skip("no tmpfs to mount read-only here (as root, permission bits do not stop a write)")
    shutil.copytree(library_reference, disk / "run")
    subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
    for extra in (["--out", str(disk / "run"), "--resume"], ["--out", str(disk / "new")]):
        done = subprocess.run(library_cmd + extra, env=child_env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 2 and done.stderr.strip().count("\n") == 0, done.stderr
        assert "cannot write in output folder" in done.stderr and "Read-only file system" in done.stderr


def wait_for(predicate, child, deadline_s=600):
    deadline = time.time() + deadline_s
    while not predicate() and child.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert child.poll() is None, "the run ended first"


@pytest.mark.slow
def test_a_signal_while_compiling_ends_the_run_at_once(tmp_path, library_cmd, child_env):
    """SIGTERM after the run folder is claimed, before the first chunk (its compile) ends: exit 130
    in seconds with one line, not a wait for the chunk, a traceback or a silent 143."""
    out = tmp_path / "out"
    err = open(tmp_path / "err", "w+")
    child = subprocess.Popen(library_cmd + ["--out", str(out)], env=child_env, stdout=subprocess.DEVNULL, stderr=err)
    wait_for(lambda: (out / "library-d32" / "run.json").exists(), child)
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=120) == 130
    text = (tmp_path / "err").read_text()
    assert "stopped by SIGTERM" in text and "--resume" in text and "Traceback" not in text, text
    assert not (out / "library-d32" / "state" / "1").exists()


@pytest.mark.slow
def test_a_second_ctrl_c_stops_at_once_and_resume_under_other_code_needs_its_flag(
        tmp_path, library_cmd, library_reference, child_env):
    """The first SIGINT says at once that the chunk in flight will be saved; a second ends the run
    at once, keeping the last saved checkpoint. Resumed by other code (here a copy of the package
    with one comment added) the run stops with exit 2 unless --resume-any-code; with it, the run
    ends as an uninterrupted one and metrics.json records where it resumed and what wrote that."""
    import shutil

    out = tmp_path / "out"
    err_path = tmp_path / "err"
    with open(err_path, "w") as err:
        child = subprocess.Popen(library_cmd + ["--out", str(out)], env=child_env, stdout=subprocess.DEVNULL, stderr=err)
        wait_for(lambda: (out / "library-d32" / "state" / "1").exists(), child)
        child.send_signal(signal.SIGINT)
        wait_for(lambda: "stopping once the chunk in flight" in err_path.read_text(), child, 120)
        child.send_signal(signal.SIGINT)
        assert child.wait(timeout=120) == 130
    text = err_path.read_text()
    assert "stopped by SIGINT; the newest complete checkpoint" in text and "Traceback" not in text, text
    first_source = metrics.source_digest()

    other = tmp_path / "other"
    shutil.copytree(pathlib.Path(checkpoints.__file__).parents[1], other / "sfjax", ignore=shutil.ignore_patterns("__pycache__"))
    with open(other / "sfjax" / "config.py", "a") as f:
        f.write("\n# another version of the code\n")
    env = {**child_env, "PYTHONPATH": str(other)}
    # run from the copy's folder: python -m puts the working directory first on the path
    refused = subprocess.run(library_cmd + ["--out", str(out), "--resume"], env=env, cwd=other, capture_output=True,
                             text=True)
    assert refused.returncode == 2 and "--resume-any-code" in refused.stderr, refused.stderr
    subprocess.run(library_cmd + ["--out", str(out), "--resume", "--resume-any-code"], env=env, cwd=other, check=True,
                   capture_output=True)
    m_res = assert_same_run(out, library_reference)
    saved = json.loads((out / "library-d32" / "metrics.json").read_text())
    assert m_res.timing.resumed["step"] in (1500, 3000) and m_res.timing.resumed["written_by"]["source"] == first_source
    assert saved["provenance"]["source"] not in (first_source, "unknown")
