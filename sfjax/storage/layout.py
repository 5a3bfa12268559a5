"""Every name a run writes, in one place: the run folders' names, and what each ``Run`` folder holds.

A library's run folder holds ``library/`` (its orbax checkpoint) and, once drawn, ``figures/``; a
transfer's ``params/`` (its agents' checkpoint); both ``state/`` (the training state, saved every
chunk), ``metrics.json``, ``curves.npz``, ``eval.csv``, ``final_returns.csv``, a plot of the curves, ``show.gif``,
``run.json``, the lock and ``tensorboard/`` (the live curves). A protocol's folder holds its phases' run folders and ``protocol.json``
(which records them), ``REPORT.md``, ``summary.json`` and Figure 4; a sweep's, a folder per cell
(with its transfer's folder inside), ``sweep-phases.json``, ``sweep.csv`` and its plots.
"""

from __future__ import annotations

import dataclasses
import pathlib

MARKER = "run.json"  # the command, settings and command line that started a run folder
STATE = "state"  # a run's training state, checkpointed after every chunk
LIBRARY = "library"  # a library's orbax checkpoint
PARAMS = "params"  # a transfer's orbax checkpoint of its GPI and fine-tuned agents
METRICS = "metrics.json"
CURVES = "curves.npz"  # beside metrics.json: every agent's training episodes and evaluations (``storage.metrics``)
FIGURES = "figures"
TENSORBOARD = "tensorboard"  # the live curves' event files, a folder per agent (``storage.live_curves``)
PROTOCOL_LOG = "protocol.json"  # a protocol's finished phases, with their folders and timings
SWEEP_LOG = "sweep-phases.json"  # a sweep's finished phases


def _arm(arm: str) -> str:
    """A run name's ending for the arm it runs (``Env.name``: "" for the default arm)."""
    return f"-{arm}" if arm else ""


def library_name(d: int | str, arm: str = "") -> str:
    return f"library-d{d}{_arm(arm)}"


def transfer_name(d: int, tasks: str, finetune: bool = False, w_fit: str | None = None, w_lr: float | None = None,
                  overrides: dict | None = None, arm: str = "") -> str:
    """A transfer of a library of dimension d to the task set named ``tasks``; ``w_fit``: a w' fit
    other than the default, which the name then carries, as it carries every other option."""
    name = f"transfer-{tasks}-d{d}" + ("-finetune" if finetune else "") + (f"-{w_fit}" if w_fit else "")
    name += f"-wlr{w_lr:g}" if w_lr is not None else ""
    return name + "".join(f"-{field}{value}" for field, value in sorted((overrides or {}).items())) + _arm(arm)


def sweep_name(fields: list[str], family: str | None = None, arm: str = "") -> str:
    """A sweep: the fields it sweeps, and the family its cells transfer to."""
    return "sweep-" + "-".join(fields) + (f"-then-{family}" if family else "") + _arm(arm)


def protocol_name(preset: str, arm: str = "") -> str:
    return f"protocol-{preset}{_arm(arm)}"


def cell_name(cell: dict) -> str:
    """A sweep cell's run and folder name, as run folders name their fields: "lambda_aux0.1-d8"."""
    return "-".join(f"{field}{value:g}" if isinstance(value, float) else f"{field}{value}" for field, value in cell.items())


def cell_transfer_name(family: str) -> str:
    """The folder, inside a sweep cell's, of the cell's library transferred to ``family``."""
    return f"transfer-{family}"


@dataclasses.dataclass(frozen=True)
class Run:
    """A run folder and the paths of what it holds."""

    path: pathlib.Path

    def __truediv__(self, name: str) -> Run:
        """A run folder inside this one (a protocol's phase, a sweep's cell, a cell's transfer)."""
        return Run(self.path / name)

    library = property(lambda self: self.path / LIBRARY)
    params = property(lambda self: self.path / PARAMS)
    state = property(lambda self: self.path / STATE)
    metrics = property(lambda self: self.path / METRICS)
    eval_csv = property(lambda self: self.path / "eval.csv")
    final_returns = property(lambda self: self.path / "final_returns.csv")
    marker = property(lambda self: self.path / MARKER)
    show_gif = property(lambda self: self.path / "show.gif")
    figures = property(lambda self: self.path / FIGURES)
    tensorboard = property(lambda self: self.path / TENSORBOARD)
    figures_json = property(lambda self: self.path / FIGURES / "figures.json")
    protocol_log = property(lambda self: self.path / PROTOCOL_LOG)
    report = property(lambda self: self.path / "REPORT.md")
    summary = property(lambda self: self.path / "summary.json")
    sweep_log = property(lambda self: self.path / SWEEP_LOG)
    sweep_csv = property(lambda self: self.path / "sweep.csv")

    def figure(self, n: int) -> pathlib.Path:
        """The paper's Figure n (5 or 6) of a library, in its figures/."""
        return self.path / FIGURES / f"figure{n}.png"

    def plot(self, name: str) -> pathlib.Path:
        """A PNG of the run: its curves ("library", "transfer_speed"), a sweep's field, Figure 4's panel."""
        return self.path / f"{name}.png"

    def show_seed(self, seed: int) -> pathlib.Path:
        """The GIF ``show`` draws of one seed, beside the run's own show.gif."""
        return self.path / f"show-seed{seed}.gif"

    def state_of(self, phase: str) -> pathlib.Path:
        """The training state of one phase of a run of several (a protocol's, a sweep's)."""
        return self.path / STATE / phase
