"""Every PRNG key a run draws, from the absolute seed number and what the key is for.

Seed s's key for a purpose is the s-th key of ``jax.random.split(jax.random.key(purpose), n)``:
JAX's split is partitionable (the s-th key does not depend on n), so seed s of a run of seeds
first, ..., first + seeds - 1 draws what seed s of a larger run from 0 draws, whatever ran beside it.
"""

from __future__ import annotations

import jax

# one base key per use, so that no two uses of a seed share a stream
TRAIN = 0  # a phase's training and evaluation (``sfjax.loop.driver``)
HELD_OUT = 10_000  # a transfer's held-out random episodes, one set for every seed (``sfjax.phases.measure``)
ON_POLICY = 10_001  # a transfer's on-policy episodes of each agent
SKILLS = 10_002  # each library skill's episodes on the new tasks
CONSTANT = 10_003  # the constant-action reference's episodes (``sfjax.phases.measure.constant_action_returns``)
SHOW = 20_000  # the episodes ``sfjax.views.show`` draws
FIGURES = 30_000  # the random states and the greedy episode of Figures 5 and 6


def seed_keys(purpose: int, first: int, seeds: int) -> jax.Array:
    """The keys of seeds first, ..., first + seeds - 1 for ``purpose``: shape (seeds,)."""
    return jax.random.split(jax.random.key(purpose), first + seeds)[first:]
