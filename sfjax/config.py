"""Configuration: frozen dataclasses, static fields apart from the numbers that vmap.

Defaults are the paper's Appendix A where it gives one. What the paper leaves open, and why:
- widths: two hidden layers of 64 for phi and Psi, one of 32 for each auxiliary head; the
  paper's Figure 2 is not legible in our copy, and 64 is ample for a 4-dimensional state
  (128 units and batch 64 cost 3x the CPU time, measured);
- batch 32, one gradient step per environment step: the usual DQN cadence;
- buffer of 100K transitions: the whole library phase fits, so nothing is forgotten;
- L_r and L_SF are mean squared errors (the paper writes norms without naming them);
  L_aux uses Euclidean norms as written in Section 5.2;
- greedy evaluation every 5K steps, 4 episodes per task.

Which transitions train what (off-policy):
- L_r trains w_j only on transitions of episodes whose task was j: the agent observes one
  reward per step, that of the current episode's task;
- L_SF trains every skill Psi_j on every sampled transition, with its own greedy action
  a*_j = argmax_a Psi_j^-(s', a)^T w_j in the target;
- the auxiliary heads train on every sampled transition.

Reward-based agents use phi(s, a) = [r_1, ..., r_D](s, a) and learn w_j through the same L_r as
representation-based ones; with exact features it converges to the one-hot vector e_j within
the first few thousand updates, and the code keeps a single path. The two kinds see different
data, in the baseline's favour: the reward agent's phi holds every library reward of every
transition and its Psi reads the raw state, while a learnt-feature agent observes one reward a
step (its episode's task) and its Psi reads phi.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from flax import struct

# Agent name -> its Config fields. Agents that differ by their loss weights alone share one
# compiled program: the weights are numbers on the vmapped variant axis (``LossWeights``).
AGENTS = {
    "representation": dict(features="learnt", detach=1.0, lambda_aux=0.005),
    "reward": dict(features="reward", detach=1.0, lambda_aux=0.0),
    "attached": dict(features="learnt", detach=0.0, lambda_aux=0.005),
    "no-aux": dict(features="learnt", detach=1.0, lambda_aux=0.0),
}
LOSS_WEIGHTS = ("detach", "lambda_aux", "lambda_fw")  # the Config fields that vmap
FINETUNED, SCRATCH = " fine-tuned", "from scratch"  # in display names


class AgentId(NamedTuple):
    """One agent of a program, typed: which agent (a name of AGENTS), its role ("library": a
    library's skill learner; "gpi", "finetuned", "scratch": a transfer's agents), and which of the
    program's runs it belongs to (say "d32" or "goal-d8"; "" where the program runs one). The
    programs, groups and drivers key on it; ``name`` is the one display name the outputs key on."""

    agent: str
    role: str = "library"
    run: str = ""

    @property
    def name(self) -> str:
        return {"finetuned": self.agent + FINETUNED, "scratch": SCRATCH}.get(self.role, self.agent)

    def __str__(self) -> str:
        return f"{self.run}: {self.name}" if self.run else self.name


def paper_first(name: str) -> tuple:
    """A display name's place in every default listing (GIF rows, summaries): the paper's method
    first, then the other agents as AGENTS lists them, each agent's fine-tuned run after the plain
    ones, the learner from scratch last."""
    agent = name.removesuffix(FINETUNED)
    return (name == SCRATCH, name.endswith(FINETUNED), list(AGENTS).index(agent) if agent in AGENTS else len(AGENTS))


@struct.dataclass
class LossWeights:
    """A config's loss weights as the program reads them, stacked over the variant axis."""

    detach: float = 1.0
    lambda_aux: float = 0.005
    lambda_fw: float = 0.5


@dataclasses.dataclass(frozen=True)
class Config:
    features: str = "learnt"  # "learnt" (representation-based) or "reward" (reward-based)
    d: int = 32  # feature dimension of learnt features (reward features have one per task)
    hidden: int = 64
    aux_hidden: int = 32
    gamma: float = 0.9
    learning_rate: float = 5e-4
    epsilon: float = 0.1
    target_period: int = 1_000
    learning_starts: int = 2_000
    steps: int = 100_000
    batch_size: int = 32
    buffer_size: int = 100_000
    eval_every: int = 5_000
    eval_episodes: int = 4
    # which parts learn: "all" (library phase, or a learner from scratch), "w" (transfer), or
    # "finetune" (transfer that also trains one new skill per task: Agent.new_skills)
    train: str = "all"
    # how w is fitted: "adam" on L_r at w_learning_rate (None: learning_rate), or "lstsq": ridge
    # regression of r on phi(s, a) over all the agent's transitions of each task, kept as running
    # sums phi phi^T and phi r, w = (sum phi phi^T + ridge I)^-1 sum phi r after every step from
    # learning_starts on (the warm-up's transitions are in the sums, as samples collected first)
    w_fit: str = "adam"
    w_learning_rate: float | None = None
    ridge: float = 1e-3
    # the loss weights (LOSS_WEIGHTS), set by the agent (AGENTS)
    detach: float = 1.0  # 1: Psi's input from phi is detached; 0: Psi's gradient flows into phi
    lambda_aux: float = 0.005  # L_aux's weight
    lambda_fw: float = 0.5  # the forward-prediction term's weight within L_aux
    # Psi_j(s, a) = phi(s, a) + gamma N_j(s, a), the SF network N predicting only what follows the
    # first step (the paper's "forcing the Bellman equation", Sec. 4.1), or Psi_j = N_j (False).
    # Learnt features only: reward features phi = [r_1..r_D](s, a, s') need s', unknown when the
    # agent scores the actions it has not taken, so a reward-feature config is never forced
    # (__post_init__ sets False, which the stored config then records)
    forced: bool = True
    # the chunk compiled by LLVM at optimization level 1 (``loop.compile_time.RUN_ONCE``), not the
    # default: on the 2-core CPU a third to half less compile, steps up to 10% slower, other float32
    # rounding; for runs short enough that compiling is most of their wait (the tiny preset)
    fast_compile: bool = False

    def __post_init__(self):
        checks = {
            "features": self.features in ("learnt", "reward"),
            "train": self.train in ("all", "w", "finetune"),
            "w_fit": self.w_fit in ("adam", "lstsq"),
            "w_learning_rate": self.w_learning_rate is None or self.w_learning_rate > 0,
            "ridge": self.ridge > 0,
            "d": self.d > 0,
            "hidden": self.hidden > 0,
            "aux_hidden": self.aux_hidden > 0,
            "learning_rate": self.learning_rate > 0,
            "eval_episodes": self.eval_episodes > 0,
            "steps": self.steps > 0,
            "batch_size": self.batch_size > 0,
            "buffer_size": self.buffer_size > 0,
            "eval_every": self.eval_every > 0,  # make_train also needs multiples of the episode length
            "target_period": self.target_period > 0,
            "learning_starts": self.learning_starts >= 0,
            "gamma": 0.0 <= self.gamma < 1.0,
            "epsilon": 0.0 <= self.epsilon <= 1.0,
            "detach": 0.0 <= self.detach <= 1.0,
            "lambda_aux": self.lambda_aux >= 0.0,
            "lambda_fw": self.lambda_fw >= 0.0,
        }
        if self.features == "reward" and self.forced:
            object.__setattr__(self, "forced", False)  # see the field; frozen, so set once here
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"invalid config value for {', '.join(bad)}: {self}")
        if self.steps % self.eval_every:
            raise ValueError(f"steps ({self.steps}) must be a multiple of eval_every ({self.eval_every})")


# How a transfer fits w' (its GPI and fine-tuned agents' Config.w_fit; a library fits w by Adam on
# L_r). The paper learns w' from the transfer's 1K-th step (Section 5.3, Appendix A) and gives one
# Adam rate for everything (5e-4); it names no other fit. Ours: ridge least squares, a departure
# chosen by the w' study's criterion, fixed before its returns were read: of four fits, the one
# whose phi^T w' predicts the tasks' rewards best on data it was not fitted on (held-out random
# transitions and the agent's own greedy episodes; results/w-study/). Every fit starts learning at
# learning_starts. ``transfer --w-fit adam [--w-lr RATE]`` gives the others.
TRANSFER_W_FIT = "lstsq"


@dataclasses.dataclass(frozen=True)
class Preset:
    """A scale of the protocol, the one table the command line, the API and the protocol read."""

    seeds: int
    library: dict  # Config fields of a library (the rest: Config's defaults)
    transfer_steps: int


PRESETS = {
    # minutes on a 2-core CPU: the whole pipeline, the claims' direction
    "quick": Preset(3, dict(steps=20_000, eval_every=2_000, buffer_size=20_000), 5_000),
    # the paper's protocol (Section 5.2, Appendix A)
    "paper": Preset(10, {}, 10_000),
    # every phase end to end in a few minutes of a 2-core CPU, for tests: its numbers mean nothing
    "tiny": Preset(2, dict(steps=1_000, eval_every=500, learning_starts=500, target_period=500, buffer_size=1_000,
                           hidden=16, aux_hidden=8, batch_size=8, eval_episodes=1, fast_compile=True), 2_000),
}


def agent_configs(cfg: Config, names: list[str]) -> dict[str, Config]:
    """The config each named agent runs with: ``cfg`` with the agent's feature kind and loss weights."""
    unknown = [name for name in names if name not in AGENTS]
    if unknown:
        raise ValueError(f"unknown agent {', '.join(unknown)}; choose from {', '.join(AGENTS)} or all")
    return {name: dataclasses.replace(cfg, **AGENTS[name]) for name in names}


def loss_weights(cfg: Config) -> LossWeights:
    return LossWeights(**{field: getattr(cfg, field) for field in LOSS_WEIGHTS})


def program_config(cfg: Config) -> Config:
    """``cfg`` with its loss weights at their defaults: what decides a compiled program (configs
    that differ by their weights alone are variants of one)."""
    return dataclasses.replace(cfg, **{field: getattr(Config, field) for field in LOSS_WEIGHTS})
