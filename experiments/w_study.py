"""How w' is fitted, against how fast and how well GPI transfers: the w' study.

Every agent of each library transfers to the goal and the speed tasks by GPI alone, with w'
fitted by Adam at each rate of --w-lrs and by ridge regression (lstsq), evaluated every
--eval-every steps (the default 1K cadence cannot show a ~2K plateau); all of one library's cells
in one compiled program, resumable after a kill. Each cell is a transfer run folder under --out
(``transfer-<family>-d<d>-<fit>``: per-seed metrics.json, curves.npz, final_returns.csv), listed in
cells.json; W_STUDY.md and w_study.json hold the table computed from those folders alone (run the
same command again, or ``--table-only``, to rebuild it without training): per cell and agent, the
final return, the knee (80% of the way from the random agent's return to the final one) and the 95%
reading with their seed-bootstrap intervals, and the NMSE of phi^T w' on held-out random-policy
transitions and on-policy, each over seeds; above it, the criterion that chooses the default fit
from those NMSEs alone (``criterion``). The speed rows get a reference: the
best constant action's return per task (``sfjax.phases.measure.constant_action_returns``).

Usage: python experiments/w_study.py --library runs/protocol/library-d8 [--library DIR ...]
       [--out runs/w-study] [--steps 10000] [--eval-every 200] [--eval-episodes 4] [--table-only]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

from sfjax import tasks as tasks_lib
from sfjax.envs import reacher
from sfjax.loop import progress
from sfjax.phases.measure import constant_action_returns
from sfjax.phases.transfer import Spec, train_transfers, write_transfer
from sfjax.storage import files, layout, metrics, stored
from sfjax.phases import report

W_LRS = (5e-4, 5e-3, 5e-2)  # 5e-4: the library's learning rate (the only rate the paper gives)
FAMILIES = ("goal", "speed")
CELLS = "cells.json"  # folder -> its labels (d, family, fit, library)


def fits(w_lrs) -> dict[str, dict]:
    """Fit name -> transfer_groups' w' keywords."""
    return {**{f"adam-{lr:g}": dict(w_fit="adam", w_lr=lr) for lr in w_lrs}, "lstsq": dict(w_fit="lstsq")}


def cell_folder(family: str, d: int, fit: str) -> str:
    return f"transfer-{family}-d{d}-{fit}"


def train_library(library: stored.Library, out: pathlib.Path, args, shown) -> None:
    """Every family and fit of one library: one program, each cell written as a run folder."""
    cells = [(family, name, fit) for family in FAMILIES for name, fit in fits(args.w_lrs).items()]
    specs = [Spec(f"d{library.d}-{family}-{name}", library, tasks_lib.named_family(family, reacher.ENV).tasks,
                  dict(steps=args.steps, finetune=False, eval_every=args.eval_every, scratch=False,
                       overrides={"eval_episodes": args.eval_episodes}, **fit))
             for family, name, fit in cells]
    results = train_transfers(specs, shown, layout.Run(out).state_of(f"d{library.d}"), desc=f"w' study, d = {library.d}")
    for (family, name, _), result in zip(cells, results):
        write_transfer(out / cell_folder(family, library.d, name), result, library, tasks_lib.named_family(family, reacher.ENV), sys.argv)


def table(out: pathlib.Path) -> list[dict]:
    """One row per cell and agent, from the cells' run folders."""
    rows = []
    for folder, labels in files.read_json(out / CELLS).items():
        for agent, m in metrics.read_metrics((layout.Run(out) / folder).metrics).items():
            nmse = {k: np.asarray(getattr(m.measured, k)).mean(-1)
                    for k in ("reward_prediction_nmse", "reward_prediction_nmse_on_policy")}
            rows.append({**labels, "agent": agent.name, "final_return": [float(x) for x in report.final(m)],
                         "knee": report.plateau_step_80(m), "knee_ci": report.seed_interval(m, report.plateau_step_80),
                         "step_to_95": report.plateau_step_95(m),
                         "step_to_95_ci": report.seed_interval(m, report.plateau_step_95),
                         "nmse_held_out": [float(x) for x in metrics.mean_ci(nmse["reward_prediction_nmse"])],
                         "nmse_on_policy": [float(x) for x in metrics.mean_ci(nmse["reward_prediction_nmse_on_policy"])],
                         "seeds": int(m.eval_return.shape[0])})
    return rows


def criterion(rows: list[dict]) -> dict:
    """The default fit's criterion, fixed before any return is read: how well phi^T w' predicts each
    task's reward on data the fit never saw. Per library, family and agent, the fit of lowest mean
    NMSE on held-out random-policy transitions and the one on the agent's own greedy episodes each
    score a point; the fit of most points is chosen (a tie: the lower median held-out NMSE)."""
    fits_ = sorted({r["fit"] for r in rows})
    points = {fit: {"held_out": 0, "on_policy": 0} for fit in fits_}
    groups = {(r["d"], r["family"], r["agent"]) for r in rows}
    for group in groups:
        mine = [r for r in rows if (r["d"], r["family"], r["agent"]) == group]
        for what in ("held_out", "on_policy"):
            points[min(mine, key=lambda r: r[f"nmse_{what}"][0])["fit"]][what] += 1
    median = {fit: float(np.median([r["nmse_held_out"][0] for r in rows if r["fit"] == fit])) for fit in fits_}
    chosen = max(fits_, key=lambda fit: (sum(points[fit].values()), -median[fit]))
    return {"groups": len(groups), "points": points, "median_held_out": median, "chosen": chosen}


def markdown(rows: list[dict], reference: dict | None, chosen: dict) -> str:
    """The criterion's table, then the returns; the speed family's reference row: the best constant
    action's return, averaged over tasks."""
    lines = [f"Criterion (over {chosen['groups']} library, family and agent groups): the fit of lowest reward-prediction "
             "NMSE of phi^T w' on data it never saw scores a point, on held-out random-policy transitions and on the "
             f"agent's own greedy episodes. Chosen: **{chosen['chosen']}**.", "",
             "| w' fit | lowest held-out NMSE (groups) | lowest on-policy NMSE (groups) | median held-out NMSE |",
             "| --- | --- | --- | --- |"]
    lines += [f"| {fit} | {p['held_out']} | {p['on_policy']} | {chosen['median_held_out'][fit]:.3f} |"
              for fit, p in chosen["points"].items()]
    lines += ["", "| d | family | w' fit | agent | final return | knee (80%) | 95% reading | held-out NMSE | on-policy NMSE |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    interval = lambda step, ci: f"{step} [{ci[0]}-{ci[1]}]"
    lines += [f"| {r['d']} | {r['family']} | {r['fit']} | {r['agent']} | {report.fmt(r['final_return'])} | "
              f"{interval(r['knee'], r['knee_ci'])} | {interval(r['step_to_95'], r['step_to_95_ci'])} | "
              f"{report.fmt(r['nmse_held_out'], 3)} | {report.fmt(r['nmse_on_policy'], 3)} |" for r in rows]
    if reference:
        lines.append(f"| | speed | best constant action | (reference) | {reference['mean']:.1f} | | | | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", action="append", default=[], type=pathlib.Path,
                        help="a library run folder (holding library/); repeat for several")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/w-study"))
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--eval-every", type=int, default=200)
    parser.add_argument("--eval-episodes", type=int, default=4, help="greedy episodes per task an evaluation")
    parser.add_argument("--w-lrs", default=",".join(f"{lr:g}" for lr in W_LRS), type=lambda s: [float(x) for x in s.split(",")],
                        help="Adam rates of w'")
    parser.add_argument("--table-only", action="store_true", help="rebuild W_STUDY.md from the cells under --out")
    progress.add_flags(parser)
    args = parser.parse_args(argv)
    out, shown = args.out, progress.mode(args.progress)
    try:
        libraries = [stored.load_library(layout.Run(folder).library, reacher.ENV) for folder in args.library]
    except stored.LibraryError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cells = files.read_json(out / CELLS) if (out / CELLS).exists() else {}
    for library in [] if args.table_only else libraries:
        mine = {cell_folder(family, library.d, name): {"d": library.d, "family": family, "fit": name,
                                                       "library": str(library.path.parent)}
                for family in FAMILIES for name in fits(args.w_lrs)}
        if all(((layout.Run(out) / folder).metrics).exists() for folder in mine):
            continue
        start = time.perf_counter()
        train_library(library, out, args, shown)
        prov = metrics.provenance(sys.argv, {})
        ran = {"wall_s": time.perf_counter() - start, "device": prov["device"], "commit": prov["commit"]}
        for labels in mine.values():
            labels.update(ran)
        cells.update(mine)
        files.write_json(out / CELLS, cells)
    if not cells:
        print(f"error: no cells under {out}: pass --library", file=sys.stderr)
        return 2
    reference = constant_action_returns(reacher.ENV, tasks_lib.named_family("speed", reacher.ENV).tasks, seeds=10)
    rows = table(out)
    chosen = criterion(rows)
    metrics.write_json(out / "w_study.json", {"criterion": chosen, "rows": rows, "constant_action": reference})
    files.write_text(out / "W_STUDY.md", markdown(rows, reference, chosen))
    print(markdown(rows, reference, chosen))
    return 0


if __name__ == "__main__":
    sys.exit(main())
