"""sfjax.ahead: an executable compiled ahead from shapes serves the same program, and only it."""

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import ahead


def scaled_by(c: np.ndarray):
    return jax.jit(lambda x: x * c, donate_argnums=0)  # a new jit object each time, as each phase builds its own


def test_the_same_program_gets_the_executable_compiled_ahead_and_another_program_its_own():
    c = np.linspace(0, 1, 1000, dtype=np.float32)  # a large constant: left out of printed text by default
    shape = jax.ShapeDtypeStruct((1000,), jnp.float32)
    ready = ahead.compile_ahead(scaled_by(c), shape)
    assert ahead.executable(scaled_by(c.copy()), jnp.ones(1000)) is ready
    other = c.copy()
    other[500] += 1.0
    exe = ahead.executable(scaled_by(other), jnp.ones(1000))
    assert exe is not ready
    np.testing.assert_array_equal(exe(jnp.ones(1000)), other)
    assert ahead.executable(scaled_by(c), jnp.ones((2, 1000))) is not ready  # other shapes
    ahead.clear()
    assert ahead.executable(scaled_by(c), jnp.ones(1000)) is not ready
