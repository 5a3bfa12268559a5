import os
import pathlib
import subprocess
import sys
import tempfile
import time

import filelock
import jax
import pytest

# Tests compile the same programs more than once (MJX compiles cost 10-30 s on a 2-core CPU):
# a compilation cache lets a repeated compile be a cache hit. Its path is fixed, so it outlives a
# run: a later suite on the same machine starts warm (about 2.4x faster than from empty).
CACHE = os.path.join(tempfile.gettempdir(), "sfjax-test-jax-cache")
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

# The modules that compile the most, in order of their time from an empty cache (17 Dec: 534, 388,
# 211, 169, 149, 111 and 115 s): run first, so that under --dist loadscope (a module to a worker)
# the long ones start at once and the short ones fill in around them. pyproject turns off
# pytest-xdist's own reordering, by number of tests, which started the 11 s module of 25 tests first.
SLOWEST_FIRST = ["test_protocol", "test_transfer", "test_reliability", "test_train", "test_sweep", "test_library", "test_api",
                 "test_sharding"]


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.stem, len(rank)))  # stable: a module's own order kept


@pytest.fixture(scope="session")
def child_env() -> dict:
    """Environment of child processes: they share the tests' compilation cache, so only the
    first one compiles."""
    return {**os.environ, "JAX_COMPILATION_CACHE_DIR": CACHE, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1"}


@pytest.fixture(scope="session")
def library_cmd() -> list[str]:
    """A short library run as a child process: the representation agent, 2 seeds, the quick preset
    at 4500 steps (3 chunks of 1500; learning starts at 2000, so the second and third chunks learn,
    and a signal sent as the first checkpoint appears lands with a chunk still to run)."""
    return [sys.executable, "-m", "sfjax.run", "library", "--agents", "representation", "--seeds", "2",
            "--steps", "4500", "--no-progress", "--no-video"]


@pytest.fixture(scope="session")
def library_reference(tmp_path_factory, worker_id, library_cmd, child_env) -> pathlib.Path:
    """The output folder of library_cmd run uninterrupted, which the resume, SIGTERM and sharding
    tests compare against and the transfer restore test transfers from: run once a session, by whichever pytest-xdist worker asks first (the
    others wait on a file lock in the session's shared temporary folder). Read it, never write it."""
    shared = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent
    out = shared / "library-reference"
    with filelock.FileLock(f"{out}.lock"):
        if not (out / "library-d32" / "library").is_dir():
            subprocess.run(library_cmd + ["--out", str(out), "--force"], check=True, env=child_env, capture_output=True)
    return out


@pytest.fixture(scope="session")
def killed_once(child_env):
    """killed_once(cmd, path): run cmd as a child and SIGKILL it as soon as ``path`` exists (a
    checkpoint it writes); fails if the child ended first. Generous deadline: CI shares 2 cores."""
    def run(cmd, path, deadline_s=900):
        child = subprocess.Popen(cmd, env=child_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + deadline_s
        while not path.exists() and child.poll() is None and time.time() < deadline:
            time.sleep(0.1)
        assert child.poll() is None, "the run ended before it could be killed"
        child.kill()
        child.wait()

    return run


@pytest.fixture(scope="session")
def event_scalars():
    """event_scalars(folder) -> {tag: [(step, value), ...]}: a folder's TensorBoard event files, read
    with tensorboard's own reader."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def read(folder):
        events = EventAccumulator(str(folder))
        events.Reload()
        return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}

    return read
