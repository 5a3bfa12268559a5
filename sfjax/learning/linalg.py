"""The ridge fit's d x d solve, without LAPACK on the CPU.

jaxlib 0.10's CPU LAPACK kernels (LU, Cholesky) split a batched call into chunks on XLA's
intra-op thread pool and wait for them; that pool has one thread per core, so when as many
such calls run at once as there are cores (two lstsq groups of one program on a 2-core
machine), every thread waits on chunks no thread is left to run, and the program hangs with
no CPU in use (seen in gdb: both ``tf_XLAEigen`` threads in ``ParallelBatchMap`` under
``lapack_sgetrf_ffi``). On the CPU the system is solved by a Cholesky factorisation written in
XLA's own loops instead; elsewhere by ``jnp.linalg.solve``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _cholesky_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b, a (d, d) symmetric positive definite: a = L L^T, then two triangular solves."""
    d = a.shape[-1]
    rows = jnp.arange(d)

    def column(j, low):  # column j of L from the columns before it (row j of low holds them)
        s = a[:, j] - low @ low[j]
        return low.at[:, j].set(jnp.where(rows >= j, s / jnp.sqrt(s[j]), 0.0))

    low = jax.lax.fori_loop(0, d, column, jnp.zeros_like(a))
    # L y = b, then L^T x = y; entries not yet solved are zero, so each dot sums the solved ones
    y = jax.lax.fori_loop(0, d, lambda i, y: y.at[i].set((b[i] - low[i] @ y) / low[i, i]), jnp.zeros_like(b))
    def back(k, x):  # row i = d - 1 - k, from the last up
        i = d - 1 - k
        return x.at[i].set((y[i] - low[:, i] @ x) / low[i, i])

    return jax.lax.fori_loop(0, d, back, jnp.zeros_like(b))


def spd_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b for a symmetric positive definite (d, d) and b (d,)."""
    return jax.lax.platform_dependent(a, b, cpu=_cholesky_solve, default=jnp.linalg.solve)
