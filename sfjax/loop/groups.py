"""Groups of agents: the agents of one config, vmapped over (variant, seed) in one program.

A Group's agents share one Phase (``train.make_train``: a config, its tasks and skills) and differ
by their configs' loss weights only (``config.LossWeights``, on the variant axis). ``groups_by_config``
builds them from {agent: config}; ``merge_groups`` joins groups that differ by their tasks alone,
so that a program runs as few as it can (``sfjax.loop.driver`` runs them).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import Config, LossWeights
from sfjax.loop.phase import Phase
from sfjax.loop.program import phase_key, stack_variants


def stack_weights(weights: Sequence[LossWeights]) -> LossWeights:
    return jax.tree.map(lambda *xs: jnp.asarray(xs, jnp.float32), *weights)


@dataclasses.dataclass
class Group:
    """Agents that share one Phase (a config, its tasks and skills), on the vmapped variant axis;
    they differ by their loss weights only."""

    agents: list[config.AgentId]
    phase: Phase
    weights: LossWeights  # stacked: leading axis (variants,)
    params: dict | None = None  # starting parameters, leading axes (variants, seeds), or None: fresh
    families: tasks_lib.Task | None = None  # each variant's tasks (leading axis variants), or None: the phase's

    def __post_init__(self):
        if self.families is None:
            self.families = jax.tree.map(lambda x: np.broadcast_to(x, (len(self.agents), *np.shape(x))), self.phase.family)


def groups_by_config(configs: dict[config.AgentId, Config], make_phase: Callable[[Config], Phase],
                     params: dict | None = None) -> list[Group]:
    """One Group per distinct program (``config.program_config``): configs maps agent -> config,
    whose loss weights become the agent's variant; params, if given, agent -> params with a
    leading seed axis."""
    by_cfg: dict[Config, list[config.AgentId]] = {}
    for agent, cfg in configs.items():
        by_cfg.setdefault(config.program_config(cfg), []).append(agent)
    stack = lambda agents: None if params is None else stack_variants([params[a] for a in agents])
    return [Group(agents, make_phase(cfg), stack_weights([config.loss_weights(configs[a]) for a in agents]), stack(agents))
            for cfg, agents in by_cfg.items()]


def merge_groups(groups: Sequence[Group]) -> list[Group]:
    """Groups that differ by their tasks only (one config, the same skills, skill mask and start
    kind; tasks of one shape) as one group: say, the goal and speed transfers of one library, or
    their learners from scratch, whose "library" is their own family: learnt features use only
    its size, reward features its rewards."""
    by_key: dict = {}
    for g in groups:
        by_key.setdefault((phase_key(g.phase), g.params is None), []).append(g)
    cat = lambda trees: None if trees[0] is None else jax.tree.map(lambda *xs: np.concatenate(xs), *trees)
    return [gs[0] if len(gs) == 1 else
            Group([a for g in gs for a in g.agents], gs[0].phase, cat([g.weights for g in gs]), cat([g.params for g in gs]),
                  cat([g.families for g in gs])) for gs in by_key.values()]
