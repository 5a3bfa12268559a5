"""A grid of configs, and the paper's whole protocol, from Python and the command line alike."""

from __future__ import annotations

import dataclasses
import pathlib

from sfjax import tasks as tasks_lib
import sfjax.api.inputs as inputs
from sfjax.api._folders import DEFAULT_OUT, claimed
from sfjax.envs import arm_models, reacher
from sfjax.envs.base import Env
from sfjax.phases import protocol as protocol_lib
from sfjax.phases import sweep as sweep_lib
from sfjax.storage import layout


def sweep(grid: dict[str, list], agents: str | list[str] = "representation,reward", *, seeds: int | None = None,
          steps: int | None = None, transfer: str | None = None, preset: str = "quick",
          out: str | pathlib.Path = DEFAULT_OUT, force: bool = False, resume: bool = False, resume_any_code: bool = False,
          drop_state: bool = False, progress: bool | str = True, log: str = "tensorboard", env: Env = reacher.ENV,
          command: list[str] | None = None, arms: dict[str, list] | None = None) -> list[dict]:
    """Every cell of ``grid`` ({Config field: [values]}) and ``arms`` ({arm field: [values]}, the
    arm's edits over ``env``'s, say {"gear": [100, 200, 400]}), every combination, for every agent
    and seed, in one program, the arms data on its vmapped axis, into ``out/sweep-<fields>``; with
    ``transfer`` ("goal" or "speed") each cell's library then transfers to that family on its own
    arm, for the preset's transfer steps (``drop_state``, ``log`` and the rest as
    ``train_library``'s). Returns sweep.csv's rows: each cell's values, agent, final returns with
    95% CIs and per seed."""
    names = inputs.agent_names(agents)
    arms = inputs.check_arms(arms)
    grid = inputs.check_grid(grid, arms)
    try:
        sweep_lib.cell_envs(env, grid, arms)  # every cell's arm, built before anything compiles
    except ValueError as err:
        raise inputs.InputError(str(err)) from None
    inputs.log_kind(log)
    base = inputs.library_config(preset, 32, steps, {}, env.episode_length)
    seeds = inputs.count("seeds", inputs.preset(preset).seeds if seeds is None else seeds)
    family = None
    if transfer is not None:
        if transfer not in ("goal", "speed"):
            raise inputs.InputError(f"a sweep transfers to goal or speed, got {transfer!r}")
        family = tasks_lib.named_family(transfer, env)
    try:
        inputs.warn_if_nothing_learns(sweep_lib.cell_configs(base, names, grid, arms).values())
    except ValueError as err:
        raise inputs.InputError(f"a cell of the grid: {err}") from None
    settings = {"config": dataclasses.asdict(base), "agents": names, "grid": grid, "seeds": seeds, "family": transfer,
                "arm": arm_models.settings(env.arm), **({"arms": arms} if arms else {})}
    run_dir = pathlib.Path(out) / layout.sweep_name([*grid, *arms], transfer, env.name)
    with claimed(run_dir, "sweep", settings, force, resume, resume_any_code, command, drop_state=drop_state):
        return sweep_lib.run_sweep(base, names, grid, seeds, run_dir, env, family, inputs.preset(preset).transfer_steps,
                                   progress=progress, command=command, any_code=resume_any_code, log=log, arms=arms)


def protocol(preset: str = "quick", *, out: str | pathlib.Path | None = None, until: str | None = None,
             force: bool = False, resume: bool = False, resume_any_code: bool = False, drop_state: bool = False,
             progress: bool | str = True, log: str = "tensorboard", env: Env = reacher.ENV, command: list[str] | None = None) -> pathlib.Path:
    """The paper's protocol at ``preset`` (libraries, figures, transfers, then REPORT.md) into
    ``out`` (runs/protocol-<preset>[-<arm>] unless given), each phase one program; ``until`` stops after a
    phase ("libraries", "figures" or "transfers"), and ``resume`` runs the rest; ``drop_state``
    removes the training state once every phase is done. Returns the folder."""
    inputs.preset(preset)
    inputs.log_kind(log)
    if until is not None and until not in protocol_lib.PHASES:
        raise inputs.InputError(f"no protocol phase {until!r}; the phases are {', '.join(protocol_lib.PHASES)}")
    out = pathlib.Path(out) if out is not None else DEFAULT_OUT / layout.protocol_name(preset, env.name)
    with claimed(out, "protocol", {"preset": preset, "arm": arm_models.settings(env.arm)}, force, resume, resume_any_code, command,
                 owned=protocol_lib.OUTPUTS, drop_state=drop_state and until is None):
        protocol_lib.run_protocol(preset, out, env, progress=progress, command=command, until=until,
                                  any_code=resume_any_code, log=log)
    return out
