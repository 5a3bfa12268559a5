"""Transfer across dynamics: skill libraries trained on one arm, or on an arm drawn every episode,
transferred to other arms.

Two libraries of representation and reward features (d = 32, the preset's seeds and library
steps): one on the bundled arm, one whose every episode draws its arm from RANDOM (gear 100 or
400, damping 1 or 5). Each transfers to the goal and the speed tasks on every arm of ARMS (the
bundled arm, gear halved and doubled, damping x5, the forearm's mass doubled): GPI with phi and
Psi frozen from the library's arm, fine-tuned (one new skill per task), and the learner from
scratch on the new arm. Both families of one library and arm run in one program; each is written
as a transfer run folder (per-seed metrics.json) under OUT/<library>/, listed in cells.json, and a
killed run resumes where it stopped. DYNAMICS.md, dynamics.json and dynamics.png hold the table
and figure computed from those folders alone (``--table-only`` rebuilds them without training).

Usage: python experiments/dynamics_study.py [--out results/dynamics-study] [--preset paper] [--table-only]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sfjax import api, config  # noqa: E402
from sfjax import tasks as tasks_lib  # noqa: E402
from sfjax.envs import arm_models, reacher  # noqa: E402
from sfjax.loop import progress  # noqa: E402
from sfjax.phases import report  # noqa: E402
from sfjax.phases.transfer import Spec, train_transfers, write_transfer  # noqa: E402
from sfjax.storage import files, layout, metrics  # noqa: E402
from sfjax.views import plots  # noqa: E402

AGENTS = ["representation", "reward"]
FAMILIES = ("goal", "speed")
RANDOM = {"gear": [100.0, 400.0], "damping": [1.0, 5.0]}
LIBRARIES = {"bundled arm": {}, "random arm": RANDOM}  # library -> the values its episodes' arms are drawn from
CELLS = "cells.json"  # folder -> its labels


def forearm_mass() -> float:
    model = reacher.mj_model()
    return float(model.body_mass[arm_models.link_bodies(model, model.jnt_bodyid[1])].sum())


def arms() -> dict[str, dict]:
    """Each transfer arm's edits; the bundled arm as an edit to its own gear (the same constants)."""
    return {"bundled": {"gear": 200.0}, "gear x0.5": {"gear": 100.0}, "gear x2": {"gear": 400.0},
            "damping x5": {"damping": 5.0}, "forearm mass x2": {"forearm_mass": 2 * forearm_mass()}}


def in_random_set(edits: dict) -> bool:
    """Whether the random arm's episodes draw this arm."""
    arm = {"gear": 200.0, "damping": 1.0, **edits}
    return set(arm) == {"gear", "damping"} and all(arm[k] in v for k, v in RANDOM.items())


def library_folder(out: pathlib.Path, name: str) -> pathlib.Path:
    env = api.make_env(random=LIBRARIES[name] or None)
    return out / name.split()[0] / layout.library_name(32, env.name)


def train_libraries(out: pathlib.Path, preset: str, shown) -> None:
    for name, random in LIBRARIES.items():
        folder = library_folder(out, name)
        if layout.Run(folder).library.is_dir():
            continue
        api.train_library(AGENTS, d=32, preset=preset, out=folder.parent, resume=folder.exists(), video=False,
                          drop_state=True, progress=shown, log="none", env=api.make_env(random=random or None),
                          command=sys.argv)


def transfer(out: pathlib.Path, name: str, arm: str, edits: dict, steps: int, shown) -> dict:
    """Both families of one library on one arm, in one program; their folders' labels."""
    env = api.make_env(**edits)
    library = api.load_library(library_folder(out, name), env)
    families = {family: tasks_lib.named_family(family, env) for family in FAMILIES}
    folders = {family: library_folder(out, name).parent / layout.transfer_name(32, family, True, arm=env.name)
               for family in FAMILIES}
    labels = {str(folders[f].relative_to(out)): {"library": name, "arm": arm, "family": f, "edits": edits,
                                                 "in_random_set": in_random_set(edits)} for f in FAMILIES}
    if all(layout.Run(folder).metrics.is_file() for folder in folders.values()):
        return labels
    start = time.perf_counter()
    specs = [Spec(family, library, families[family].tasks, dict(steps=steps, finetune=True)) for family in FAMILIES]
    state = layout.Run(library_folder(out, name).parent).state_of(f"transfer-{env.name}")
    results = train_transfers(specs, shown, state, desc=f"{name} library, {arm} arm")
    for family, result in zip(FAMILIES, results):
        write_transfer(folders[family], result, library, families[family], sys.argv)
    prov = metrics.provenance(sys.argv, {})
    for entry in labels.values():
        entry.update(wall_s=round(time.perf_counter() - start, 1), device=prov["device"], commit=prov["commit"])
    return labels


def table(out: pathlib.Path) -> list[dict]:
    """One row per cell and agent: its final greedy return (mean over tasks) over seeds, and per seed."""
    rows = []
    for folder, labels in files.read_json(out / CELLS).items():
        for agent, m in metrics.read_metrics((layout.Run(out) / folder).metrics).items():
            per_seed = m.final_return.mean(-1)
            rows.append({**{k: labels[k] for k in ("library", "arm", "family", "in_random_set")}, "agent": agent.name,
                         "final_return": [float(x) for x in report.final(m)],
                         "per_seed": [round(float(x), 4) for x in per_seed], "seeds": len(per_seed)})
    return sorted(rows, key=lambda r: (r["family"], list(LIBRARIES).index(r["library"]), config.paper_first(r["agent"]),
                                       list(arms()).index(r["arm"])))


def markdown(rows: list[dict]) -> str:
    """Per family, agents by rows and arms by columns; * marks an arm the random library trained on."""
    names = list(arms())
    out = []
    for family in FAMILIES:
        mine = [r for r in rows if r["family"] == family]
        heads = [f"{a}{' *' if any(r['arm'] == a and r['in_random_set'] for r in mine) else ''}" for a in names]
        out += [f"### {family} tasks", "", "| library | agent | " + " | ".join(heads) + " |",
                "| --- | --- | " + " | ".join("---" for _ in names) + " |"]
        for library, agent in dict.fromkeys((r["library"], r["agent"]) for r in mine):
            cells = {r["arm"]: report.fmt(r["final_return"]) for r in mine if (r["library"], r["agent"]) == (library, agent)}
            out.append(f"| {library} | {agent} | " + " | ".join(cells.get(a, "") for a in names) + " |")
        out.append("")
    return "\n".join(out)


def figure(rows: list[dict], path: pathlib.Path) -> None:
    """Final return against the transfer arm per agent: a row of panels per family, a column per
    library; fine-tuned agents dotted in their agent's colour, as every sfjax plot draws them."""
    names = list(arms())
    libraries = [name for name in LIBRARIES if any(r["library"] == name for r in rows)]  # those run so far
    fig, axes = plt.subplots(len(FAMILIES), len(libraries), figsize=(6 * len(libraries), 7.5), sharey="row",
                             layout="constrained", squeeze=False)
    for row, family in zip(axes, FAMILIES):
        for ax, library in zip(row, libraries):
            mine = [r for r in rows if (r["family"], r["library"]) == (family, library)]
            for agent in dict.fromkeys(r["agent"] for r in mine):
                got = {r["arm"]: r["final_return"] for r in mine if r["agent"] == agent}
                x = [i for i, a in enumerate(names) if a in got]
                mean, half = zip(*(got[names[i]] for i in x))
                base = agent.removesuffix(config.FINETUNED)
                colour = plots.COLORS.get(base, "C9")
                ax.errorbar(x, mean, yerr=half, color=colour, capsize=3, marker="o", label=agent,
                            linestyle=":" if agent.endswith(config.FINETUNED) else "-")
            ax.set_xticks(range(len(names)), [f"{a}{' *' if in_random_set(arms()[a]) else ''}" for a in names],
                          rotation=15)
            ax.set_title(f"{family} tasks, {library} library")
            ax.grid(alpha=0.3)
        row[0].set_ylabel("final greedy return\n(mean over tasks, 95% CI over seeds)")
    axes[0][-1].legend(fontsize=8)
    fig.supxlabel("transfer arm (*: one the random-arm library's episodes drew)")
    plots.save(fig, path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/dynamics-study"))
    parser.add_argument("--preset", choices=list(config.PRESETS), default="paper")
    parser.add_argument("--table-only", action="store_true", help="rebuild the table and figure from the folders")
    progress.add_flags(parser)
    args = parser.parse_args(argv)
    out, shown = args.out, progress.mode(args.progress)
    cells = files.read_json(out / CELLS) if (out / CELLS).exists() else {}
    if not args.table_only:
        train_libraries(out, args.preset, shown)
        for name in LIBRARIES:
            for arm, edits in arms().items():
                for folder, labels in transfer(out, name, arm, edits, config.PRESETS[args.preset].transfer_steps,
                                               shown).items():
                    cells[folder] = {**cells.get(folder, {}), **labels}  # a cell done before keeps its timing
                files.write_json(out / CELLS, cells)
    rows = table(out)
    metrics.write_json(out / "dynamics.json", {"rows": rows})
    files.write_text(out / "DYNAMICS.md", markdown(rows))
    figure(rows, out / "dynamics.png")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
