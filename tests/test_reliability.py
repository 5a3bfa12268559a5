"""Resume after SIGKILL, checkpoint integrity, numerical health, existing run folders."""

import json
import signal
import subprocess
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax import checkpoints, run
from sfjax.runner import NumericalError, check_finite
from sfjax.train import ChunkMetrics


def library_result(out):
    metrics = json.loads((out / "library-d32" / "metrics.json").read_text())["representation"]
    return metrics, checkpoints.load_library(out / "library-d32" / "library").params


@pytest.mark.slow
def test_resumed_run_equals_uninterrupted_run_bit_for_bit(tmp_path, library_cmd, library_reference, child_env,
                                                          killed_once):
    """The killed run's first chunk ran in another process than the reference's, so equality is
    also determinism across processes for the same config and seed."""
    ref, killed = library_reference, tmp_path / "killed"
    killed_once(library_cmd + ["--out", str(killed)], killed / "library-d32" / "state" / "1", deadline_s=300)
    assert not (killed / "library-d32" / "library").exists()
    subprocess.run(library_cmd + ["--out", str(killed), "--resume"], check=True, env=child_env, capture_output=True)
    (m_ref, p_ref), (m_res, p_res) = map(library_result, (ref, killed))
    for key in ("episode_return", "eval_return", "losses", "random_return"):
        np.testing.assert_array_equal(m_res[key], m_ref[key])
    for a, b in zip(jax.tree.leaves(p_ref), jax.tree.leaves(p_res)):
        np.testing.assert_array_equal(a, b)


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
    state, m = same.restore(1, small_state(), {"m": np.zeros(3)})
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
    state, m = checkpoints.RunCheckpoints(tmp_path / "s", {"seeds": 1}).restore(1, small_state() | {"w": expect["w"]},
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
    assert "cannot create output folder" in capsys.readouterr().err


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
    (m_res, p_res), (m_ref, p_ref) = library_result(killed), library_result(ref)
    for key in ("episode_return", "eval_return", "losses"):
        np.testing.assert_array_equal(m_res[key], m_ref[key])
    for a, b in zip(jax.tree.leaves(p_res), jax.tree.leaves(p_ref)):
        np.testing.assert_array_equal(a, b)
