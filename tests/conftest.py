import os
import subprocess
import sys
import tempfile
import time

import jax
import pytest

# Tests compile the same programs more than once (MJX compiles cost 10-30 s on a 2-core CPU):
# a compilation cache lets a repeated compile be a cache hit. Its path is fixed, so it outlives a
# run: a later suite on the same machine starts warm (about 2.4x faster than from empty).
CACHE = os.path.join(tempfile.gettempdir(), "sfjax-test-jax-cache")
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@pytest.fixture(scope="session")
def child_env() -> dict:
    """Environment of child processes: they share the tests' compilation cache, so only the
    first one compiles."""
    return {**os.environ, "JAX_COMPILATION_CACHE_DIR": CACHE, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1"}


@pytest.fixture(scope="session")
def library_cmd() -> list[str]:
    """A short library run as a child process: the representation agent, 2 seeds, the quick preset
    at 3000 steps (2 chunks of 1500; learning starts at 2000, so the second chunk learns)."""
    return [sys.executable, "-m", "sfjax.run", "library", "--agents", "representation", "--seeds", "2",
            "--steps", "3000", "--no-progress", "--no-video"]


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
