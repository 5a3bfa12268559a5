"""How w' is fitted, against how fast and how well GPI transfers (issue 15's w' study).

Every agent of each library transfers to the goal and the speed tasks with w' fitted by Adam at
each rate of --w-lrs and by ridge regression (lstsq), evaluated every --eval-every steps (the
default 1K cadence cannot show a ~2K plateau); all of it one compiled program. Writes a JSON of
one row per (library d, family, setting, agent): final return, the step to 95% of the final
return (from the random agent's), on-policy reward-prediction NMSE, each mean and 95% CI over
seeds, with the run's provenance; ``sfjax.report`` reads it into the claims' w' table.

Usage: python experiments/w_study.py --library results/protocol-paper/library-d8 [--library DIR ...]
       [--out results/w-study/w_study.json] [--steps 10000] [--eval-every 200] [--eval-episodes 4]
       [--agents representation]
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

from sfjax import metrics, progress, report, stored
from sfjax import tasks as tasks_lib
from sfjax.transfer import Spec, train_transfers
from sfjax.envs import reacher

W_LRS = (5e-4, 5e-3, 5e-2)  # 5e-4 is the paper's single learning rate
FAMILIES = ("goal", "speed")


def settings(w_lrs) -> dict[str, dict]:
    """Setting name -> transfer_groups' w' keywords."""
    return {**{f"adam {lr:g}": dict(w_fit="adam", w_lr=lr) for lr in w_lrs}, "lstsq": dict(w_fit="lstsq")}


def study_specs(libraries: list[stored.Library], steps: int, eval_every: int, w_lrs,
                eval_episodes: int) -> list[tuple[dict, Spec]]:
    """(labels of the row, transfer spec) of every library, family and setting: GPI only."""
    return [(dict(d=lib.d, family=family, setting=name),
             Spec(f"d{lib.d} {family} {name}", lib, tasks_lib.named_family(family).tasks,
                  dict(steps=steps, finetune=False, eval_every=eval_every, scratch=False,
                       overrides={"eval_episodes": eval_episodes}, **fit)))
            for lib in libraries for family in FAMILIES for name, fit in settings(w_lrs).items()]


def rows(labels: dict, metrics_by_agent: dict) -> list[dict]:
    out = []
    for agent, m in metrics_by_agent.items():
        final_return = metrics.mean_ci(m.final_return.mean(-1))
        nmse = metrics.mean_ci(np.asarray(m.measured.reward_prediction_nmse_on_policy).mean(-1))
        out.append({**labels, "agent": agent.name,
                    "final_return": [float(x) for x in final_return], "step_to_95": report.plateau_step_95(m),
                    "nmse_on_policy": [float(x) for x in nmse], "seeds": int(m.eval_return.shape[0])})
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", action="append", required=True, type=pathlib.Path,
                        help="a library run folder (holding library/); repeat for several")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/w-study/w_study.json"))
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--eval-every", type=int, default=200)
    parser.add_argument("--eval-episodes", type=int, default=4, help="greedy episodes per task an evaluation")
    parser.add_argument("--agents", default="all", help="comma-separated library agents (each library keeps "
                        "those it holds), or all")
    parser.add_argument("--w-lrs", default=",".join(f"{lr:g}" for lr in W_LRS), help="Adam rates of w'")
    progress.add_flags(parser)
    args = parser.parse_args(argv)
    try:
        libraries = [stored.load_library(folder / "library", reacher.ENV) for folder in args.library]
        if args.agents != "all":
            keep = args.agents.split(",")  # each library keeps those of them it holds
            libraries = [dataclasses.replace(lib, params={a: p for a, p in lib.params.items() if a in keep},
                                             configs={a: c for a, c in lib.configs.items() if a in keep})
                         for lib in libraries]
            if not all(lib.params for lib in libraries):
                raise ValueError(f"a library holds none of the agents {args.agents}")
        w_lrs = [float(x) for x in args.w_lrs.split(",")]
        specs = study_specs(libraries, args.steps, args.eval_every, w_lrs, args.eval_episodes)
    except (stored.LibraryError, KeyError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    results = train_transfers([spec for _, spec in specs], progress=args.progress, desc="w' study")
    table = [row for (labels, _), result in zip(specs, results) for row in rows(labels, result.metrics)]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    metrics.write_json(args.out, {"provenance": metrics.provenance(sys.argv, {}), "wall_s": time.perf_counter() - start,
                                  "steps": args.steps, "eval_every": args.eval_every,
                                  "eval_episodes": args.eval_episodes, "rows": table})
    print(report.w_study_table(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
