"""What depends on the device JAX runs on, in one place, each branch with its reason.

- ``full_float32_matmuls``: on a GPU, float32 matrix products in full float32, not TF32;
- ``seed_sharding``: with several devices, the seeds spread over them.

(``sfjax.learning.linalg.spd_solve`` picks its kernel per platform inside the compiled program: there, not
here, since XLA chooses it at lowering.)
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def full_float32_matmuls() -> None:
    """On a GPU, float32 matrix products in full float32 ("highest"), not TF32, unless the user
    chose (JAX_DEFAULT_MATMUL_PRECISION): TF32 has broken MJX training elsewhere, and it would
    make GPU runs disagree with CPU ones. Every run calls it before it compiles, and records the
    precision in its provenance."""
    if jax.default_backend() != "cpu" and jax.config.jax_default_matmul_precision is None:
        jax.config.update("jax_default_matmul_precision", "highest")


def seed_sharding(seeds: int) -> NamedSharding | None:
    """Shard the seed axis (axis 1 of (variants, seeds, ...)) over every device JAX sees.

    Seeds are independent, so the sharded program needs no communication and computes what one
    device would. With one device, or seeds not divisible by the device count, None (one device).
    """
    devices = jax.devices()
    if len(devices) == 1 or seeds % len(devices):
        return None
    return NamedSharding(Mesh(np.array(devices), ("seed",)), PartitionSpec(None, "seed"))
