"""Forced against unforced successor features (Config.forced): what forcing the Bellman equation changes.

Six libraries, the representation agent at d = 32 and d = 8 and the attached agent at d = 32, each
forced (Psi = phi + gamma N, the paper's method) and unforced (Psi = N), trained in one program;
then each one's goal and speed transfer with fine-tuning (and the learner from scratch) in one
more. Each library and transfer is a run folder as the single commands write it, under --out;
FORCING.md and forcing.json hold the table: library return and plateau, goal and speed transfer
returns, the speed tasks' on-policy NMSE, each mean and 95% CI over seeds. A killed run resumes
with the same command (each phase from its last chunk; a finished phase is skipped).

Usage: python experiments/forcing_study.py [--preset paper] [--out runs/forcing] [--progress lines]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from sfjax import config
from sfjax import tasks as tasks_lib
from sfjax.config import AgentId
from sfjax.envs import reacher
from sfjax.loop import driver, progress
from sfjax.loop import compiled
from sfjax.phases.library import library_groups, write_library
from sfjax.phases.transfer import Spec, train_transfers, write_transfer
from sfjax.storage import files, layout, metrics, stored
from sfjax.phases import report

STUDY = {f"{agent}-d{d}-{'forced' if forced else 'unforced'}": (agent, d, forced)
         for agent, d in (("representation", 32), ("representation", 8), ("attached", 32)) for forced in (True, False)}
FAMILIES = ("goal", "speed")


def library_phase(preset: config.Preset, out: pathlib.Path, shown) -> None:
    groups, configs = [], {}
    for run, (agent, d, forced) in STUDY.items():
        configs[run], mine = library_groups(config.Config(d=d, forced=forced, **preset.library), [agent], reacher.ENV, run)
        groups += mine
    trained = driver.train_groups(compiled.merge_groups(groups), preset.seeds, desc="libraries", progress=shown,
                                  state_dir=layout.Run(out).state_of("libraries"))
    for run in STUDY:
        mine = trained.of_run(run)
        write_library(out / f"library-{run}", reacher.ENV, configs[run], preset.seeds, mine.params, mine.metrics, sys.argv)


def transfer_phase(preset: config.Preset, out: pathlib.Path, shown) -> None:
    libraries = {run: stored.load_library((layout.Run(out) / f"library-{run}").library, reacher.ENV) for run in STUDY}
    specs = [(Spec(f"{family}-{run}", library, tasks_lib.named_family(family, reacher.ENV).tasks,
                   dict(steps=preset.transfer_steps, finetune=True)), tasks_lib.named_family(family, reacher.ENV), run)
             for run, library in libraries.items() for family in FAMILIES]
    results = train_transfers([spec for spec, _, _ in specs], shown, layout.Run(out).state_of("transfers"), desc="transfers")
    for (spec, task_set, run), result in zip(specs, results):
        write_transfer(out / f"transfer-{task_set.name}-{run}-finetune", result, spec.library, task_set, sys.argv)


def table(out: pathlib.Path) -> list[dict]:
    """One row per study config, from the run folders' metrics."""
    rows = []
    for run, (agent, d, forced) in STUDY.items():
        lib = metrics.read_metrics((layout.Run(out) / f"library-{run}").metrics)[AgentId(agent)]
        row = {"agent": agent, "d": d, "forced": forced, "library": report.fmt(report.final(lib)),
               "library_plateau": report.plateaus(lib)}
        for family in FAMILIES:
            got = metrics.read_metrics((layout.Run(out) / f"transfer-{family}-{run}-finetune").metrics)
            for role in ("gpi", "finetuned", "scratch"):
                key = AgentId("representation" if role == "scratch" else agent, role)
                row[f"{family}_{role}"] = report.fmt(report.final(got[key]))
            if family == "goal":
                row["goal_plateau"] = report.plateaus(got[AgentId(agent, "gpi")])
            if family == "speed":
                nmse = got[AgentId(agent, "gpi")].measured.reward_prediction_nmse_on_policy
                row["speed_nmse_on_policy"] = report.fmt(metrics.mean_ci(nmse.mean(-1)), 3)
        rows.append(row)
    return rows


COLUMNS = {"agent": "agent", "d": "d", "forced": "forced", "library": "library return",
           "library_plateau": "library plateau step", "goal_gpi": "goal, GPI", "goal_finetuned": "goal, fine-tuned",
           "goal_scratch": "goal, from scratch", "goal_plateau": "goal plateau step, GPI", "speed_gpi": "speed, GPI", "speed_finetuned": "speed, fine-tuned",
           "speed_scratch": "speed, from scratch", "speed_nmse_on_policy": "speed, on-policy NMSE of phi^T w'"}


def markdown(rows: list[dict]) -> str:
    """The table: final greedy returns and the NMSE as mean ± 95% CI over seeds (from scratch: the
    learner from scratch of the library's config)."""
    lines = ["| " + " | ".join(COLUMNS.values()) + " |", "|" + " --- |" * len(COLUMNS)]
    return "\n".join(lines + ["| " + " | ".join(str(r[c]) for c in COLUMNS) + " |" for r in rows]) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper", choices=list(config.PRESETS))
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/forcing"))
    progress.add_flags(parser)
    args = parser.parse_args(argv)
    preset, out = config.PRESETS[args.preset], args.out
    log_path = out / "forcing-phases.json"
    log = files.read_json(log_path) if log_path.exists() else {"preset": args.preset, "phases": {}}
    if log["preset"] != args.preset:
        print(f"error: {out} holds a study of preset {log['preset']}", file=sys.stderr)
        return 2
    shown = progress.mode(args.progress)
    for name, phase in (("libraries", library_phase), ("transfers", transfer_phase)):
        if name in log["phases"]:
            continue
        start = time.perf_counter()
        phase(preset, out, shown)
        log["phases"][name] = {"wall_s": time.perf_counter() - start, **{k: metrics.provenance(sys.argv, {})[k]
                                                                           for k in ("device", "commit", "cpus")}}
        files.write_json(log_path, log)
    rows = table(out)
    metrics.write_json(out / "forcing.json", {"provenance": metrics.provenance(sys.argv, {}), "preset": args.preset,
                                              "phases": log["phases"], "rows": rows})
    files.write_text(out / "FORCING.md", markdown(rows))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
