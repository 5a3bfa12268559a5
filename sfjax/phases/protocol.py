"""The paper's whole protocol as one run: ``python -m sfjax.run protocol --preset paper|quick``.

Phases, each one compiled program, resumable after a kill (a finished phase is skipped, a phase
in flight resumes from its last chunk):
1. libraries: the d = 32 library of every agent and the d = 8 library with and without
   auxiliary tasks, in one program (one batched env step for all of them);
2. transfers: goal and speed transfer with fine-tuning from both libraries, in one program;
3. figures: Figures 5 and 6 from each library (the paper draws d = 8);
then REPORT.md: the claims against the paper, every phase's command equivalent and timings.
One progress display covers the whole protocol (phase, steps, ETA): a bar, or a line per chunk.
The run folders are those the single commands write, so each phase's output reads the same.
"""

from __future__ import annotations

import pathlib
import time
from typing import NamedTuple

from tqdm.auto import tqdm

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import Preset
from sfjax.envs import arm_models
from sfjax.envs.base import Env
from sfjax.loop import compile_time, driver
from sfjax.loop import compiled
from sfjax.loop import progress as progress_lib
from sfjax.phases.library import library_groups, write_library
from sfjax.phases.transfer import Spec, train_transfers, write_transfer
from sfjax.storage import checkpoints, files, layout, metrics, stored
from sfjax.storage.live_curves import LiveCurves
from sfjax.phases import report


LIBRARIES = {32: list(config.AGENTS), 8: ["representation", "no-aux"]}  # d -> agents
FAMILIES = ("goal", "speed")
# what a protocol writes in its --out (glob patterns): all that --force there removes
OUTPUTS = [*(layout.library_name(d) for d in LIBRARIES), layout.transfer_name("*", "*", finetune=True), layout.STATE,
           layout.PROTOCOL_LOG, "REPORT.md", "summary.json", "figure4_*.png"]


def libraries_program(library: dict, env: Env) -> tuple[dict[int, dict], list[compiled.Group]]:
    """The libraries phase's groups in ``env``, of the Config fields ``library``: ({d: {agent: config}}, groups)."""
    groups, configs = [], {}
    for d, agents in LIBRARIES.items():
        configs[d], mine = library_groups(config.Config(d=d, **library), agents, env, run=f"d{d}")
        groups += mine
    return configs, groups


class Ran(NamedTuple):
    """What a phase tells the protocol's log: the folders it wrote ([d, kind, folder under --out]:
    kind "library", "goal", "speed" or "figures"), its command equivalents, the wall time of its
    program's first chunk (its compile, or its load from the cache, and one chunk; 0 for the figures),
    and the training time of earlier runs that this one resumed."""

    folders: list[list]
    commands: list[str]
    first_chunk_s: float = 0.0
    earlier_s: float = 0.0


def _ran(folders: list[list], commands: list[str], by_agent: dict) -> Ran:
    timing = next(iter(by_agent.values())).timing  # every agent of a program shares it
    return Ran(folders, commands, float(timing.first_chunk_s), float((timing.resumed or {}).get("earlier_s", 0.0)))


def libraries_phase(preset: Preset, out: pathlib.Path, progress: tqdm | bool, env: Env, any_code: bool = False,
                    log: str = "tensorboard") -> Ran:
    configs, groups = libraries_program(preset.library, env)
    with LiveCurves(log, {f"d{d}": out / layout.library_name(d) for d in LIBRARIES}) as curves:
        trained = driver.train_groups(groups, preset.seeds, desc="libraries", progress=progress,
                                      state_dir=layout.Run(out).state_of("libraries"), any_code=any_code, curves=curves)
    folders, commands = [], []
    for d, agents in LIBRARIES.items():
        args = ["library", "--agents", ",".join(agents), "--d", str(d), *_preset_args(preset), *arm_models.flags(env.arm)]
        mine = trained.of_run(f"d{d}")
        ordered = lambda tree: {a: tree[a] for a in (config.AgentId(name, run=f"d{d}") for name in agents)}  # as listed
        write_library(out / layout.library_name(d), env, configs[d], preset.seeds, ordered(mine.params), ordered(mine.metrics),
                      args)
        folders.append([d, "library", layout.library_name(d)])
        commands.append(_command(args))
    return _ran(folders, commands, mine.metrics)


def transfer_specs(preset: Preset, libraries: dict[int, stored.Library]) -> list[tuple[Spec, tasks_lib.TaskSet]]:
    """The transfers phase: goal and speed transfer with fine-tuning from each library, each the
    program's run "<family>-d<d>" (the two families of a library share their groups)."""
    return [(Spec(f"{family}-d{d}", library, tasks_lib.named_family(family, library.env).tasks,
                  dict(steps=preset.transfer_steps, finetune=True)), tasks_lib.named_family(family, library.env))
            for d, library in libraries.items() for family in FAMILIES]


def transfers_phase(preset: Preset, out: pathlib.Path, progress: tqdm | bool, env: Env, any_code: bool = False,
                    log: str = "tensorboard") -> Ran:
    libraries = {d: stored.load_library((layout.Run(out) / layout.library_name(d)).library, env) for d in LIBRARIES}
    specs = transfer_specs(preset, libraries)
    names = {spec.run: layout.transfer_name(spec.library.d, task_set.name, finetune=True) for spec, task_set in specs}
    with LiveCurves(log, {run: out / name for run, name in names.items()}) as curves:
        results = train_transfers([spec for spec, _ in specs], progress, layout.Run(out).state_of("transfers"),
                                  desc="transfers", any_code=any_code, curves=curves)
    folders, commands = [], []
    for (spec, task_set), result in zip(specs, results):
        args = transfer_args(preset, out, task_set.name, spec.library.d)
        name = names[spec.run]
        write_transfer(out / name, result, spec.library, task_set, args)
        folders.append([spec.library.d, task_set.name, name])
        commands.append(_command(args))
    return _ran(folders, commands, results[0].metrics)


def transfer_args(preset: Preset, out: pathlib.Path, family: str, d: int) -> list[str]:
    """The single command a transfer of the phase equals, its library named as ``out`` names it."""
    return ["transfer", "--family", family, "--library", str(out / layout.library_name(d)), "--finetune",
            *_preset_args(preset)]


def figures_phase(preset: Preset, out: pathlib.Path, progress: tqdm | bool, env: Env, any_code: bool = False,
                  log: str = "tensorboard") -> Ran:
    from sfjax.phases.figures import make_figures

    runs = {d: layout.Run(out) / layout.library_name(d) for d in LIBRARIES}
    for run in runs.values():
        make_figures(stored.load_library(run.library, env), run)
    return Ran([[d, "figures", f"{layout.library_name(d)}/{layout.FIGURES}"] for d in LIBRARIES],
               [_command(["figures", "--library", str(run.path)]) for run in runs.values()])


# the figures read the libraries alone: before the transfers, so a kill in the longest phase
# leaves them done
PHASES = {"libraries": libraries_phase, "figures": figures_phase, "transfers": transfers_phase}


def phase_steps(preset: Preset) -> dict[str, int]:
    """Each phase's training steps (its share of the progress bar)."""
    return {"libraries": config.Config(**preset.library).steps, "figures": 0, "transfers": preset.transfer_steps}


def _preset_args(preset: Preset) -> list[str]:
    return ["--preset", next(n for n, p in config.PRESETS.items() if p == preset)]


def _command(args: list[str]) -> str:
    return metrics.command_line(args)


def run_protocol(preset_name: str, out: pathlib.Path, env: Env, progress: bool | str = True, command: list[str] | None = None,
                 until: str | None = None, any_code: bool = False, log: str = "tensorboard") -> str:
    """Run every phase not yet finished under ``out`` in ``env`` (up to the phase ``until``, if given: the
    rest can resume elsewhere), then write out/REPORT.md of the finished ones; returns its text."""
    if until is not None and until not in PHASES:
        raise ValueError(f"no protocol phase {until!r}; the phases are {', '.join(PHASES)}")
    names = list(PHASES)
    names = names[:names.index(until) + 1] if until else names
    preset = config.PRESETS[preset_name]
    out.mkdir(parents=True, exist_ok=True)
    log_path = layout.Run(out).protocol_log
    done = files.read_json(log_path) if log_path.exists() else {"preset": preset_name, "phases": {}}
    if done["preset"] != preset_name:
        raise checkpoints.CheckpointError(f"{out} holds a protocol of preset {done['preset']}, not {preset_name}")
    steps = phase_steps(preset)
    shown = progress_lib.mode(progress)
    bar = progress_lib.display(shown, total=sum(steps[name] for name in names), desc="protocol", unit="step",
                               initial=sum(steps[name] for name in done["phases"] if name in names))
    for i, (name, run) in enumerate(PHASES.items()):
        if name in done["phases"] or name not in names:
            continue
        bar.set_description(f"protocol [{i + 1}/{len(PHASES)}] {name}")
        if shown == "off":
            print(f"protocol [{i + 1}/{len(PHASES)}] {name}", flush=True)
        start = time.perf_counter()
        with compile_time.measured() as compiling:  # every program of the phase: its training, measures, figures
            ran = run(preset, out, bar, env=env, any_code=any_code, log=log)  # off: a disabled bar, advanced silently
        wall_s, where = time.perf_counter() - start + ran.earlier_s, metrics.provenance(None, {})
        done["phases"][name] = {"folders": ran.folders, "commands": ran.commands, "wall_s": wall_s,
                               "first_chunk_s": ran.first_chunk_s, **compiling.as_json(), "device": where["device"],
                               "commit": where["commit"]}
        files.write_json(log_path, done)
    bar.close()
    prov = metrics.provenance(command, {})
    smoke = ("**The tiny preset checks that every phase runs: its numbers mean nothing about the paper's claims** "
             "(2 seeds, 1K library steps, narrow networks). The paper preset tests them.\n\n") if preset_name == "tiny" else ""
    header = (f"# Protocol report (preset {preset_name}, {preset.seeds} seeds)\n\n{smoke}"
              f"Written by `{prov['command']}` at commit `{prov['commit']}` on {prov['device']} "
              f"(matmul precision {prov['matmul_precision']}); "
              f"versions {', '.join(f'{k} {v}' for k, v in prov['versions'].items())}. "
              f"Total wall time of the phases: {sum(p['wall_s'] for p in done['phases'].values()):.0f} s.")
    return report.write_report(out, done["phases"], header)
