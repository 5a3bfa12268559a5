import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sfjax import tasks
from sfjax.config import Config
from sfjax.envs import reacher
from sfjax.learning import linalg
from sfjax.learning.agent import make_agent
from sfjax.learning.buffer import Transition


@pytest.mark.parametrize("d", [1, 5, 32])
def test_spd_solve_matches_a_float64_solve(d):
    """Ridge-like systems (a Gram matrix plus 1e-3 I): within float32 round-off of numpy's float64 solve."""
    rng = np.random.default_rng(d)
    m = rng.normal(size=(d, 3 * d))
    a = m @ m.T / d + 1e-3 * np.eye(d)
    b = rng.normal(size=d)
    x = jax.jit(linalg.spd_solve)(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32))
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-4, atol=1e-5)


def test_lstsq_fit_calls_no_lapack_on_the_cpu():
    """The vmapped lstsq fit lowers to no LAPACK custom call on the CPU (whose batched kernels can
    hang a program that runs as many of them at once as there are cores: sfjax/learning/linalg.py)."""
    cfg = Config(d=6, hidden=16, aux_hidden=8, train="w", w_fit="lstsq")
    agent = make_agent(cfg, reacher.ENV, tasks.family("library", reacher.ENV), 2)
    params = jax.vmap(agent.init_params)(jax.random.split(jax.random.key(0), 3))
    stats = jax.vmap(lambda _: agent.init_w_stats())(jnp.arange(3))
    transition = Transition(jnp.zeros((3, 4)), jnp.zeros(3, jnp.int32), jnp.zeros((3, 4)), jnp.zeros(3, jnp.int32),
                            jnp.ones(3))
    cpu_text = lambda fn, *args: jax.jit(fn).trace(*args).lower(lowering_platforms=("cpu",)).as_text()
    assert "lapack" not in cpu_text(jax.vmap(agent.fit_w), params, stats, transition)
    assert "lapack" in cpu_text(jax.vmap(jnp.linalg.solve), jnp.ones((3, 6, 6)), jnp.ones((3, 6)))
