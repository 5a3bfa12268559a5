"""The best single library skill's return on each task of a family (an oracle choice, by true
return), for every agent of a stored library: the number that frames GPI's transfer.

Every transfer records it too ("best_skill_return" in its metrics.json); this script measures it
for a library alone, with no transfer to train. Prints and writes a JSON: per agent, the mean and
95% CI over seeds of the task-mean best-skill return, and each skill's mean return per task.

Usage: python experiments/best_skill.py --library runs/library-d32 --family speed [--out FILE]
"""

import argparse
import json
import pathlib
import sys

import numpy as np

from sfjax import measure, metrics, stored
from sfjax import tasks as tasks_lib
from sfjax.envs import reacher


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--library", type=pathlib.Path, required=True, help="a library run folder")
    parser.add_argument("--family", choices=["library", "goal", "speed"], default="speed")
    parser.add_argument("--out", type=pathlib.Path, help="the JSON (default: LIBRARY/best_skill_FAMILY.json)")
    args = parser.parse_args(argv)
    try:
        library = stored.load_library(args.library / "library", reacher.ENV)
    except stored.LibraryError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    family = tasks_lib.named_family(args.family)
    by_agent = {agent: {} for agent in library.agents}
    measure.add_best_skill_returns(by_agent, library, family.tasks)
    summary = {}
    for agent, m in by_agent.items():
        mean, half = metrics.mean_ci(m["best_skill_return"].mean(-1))
        summary[agent] = {"best_skill_return": [float(mean), float(half)], "seeds": library.seeds,
                          "skill_returns_seed_mean": np.asarray(m["skill_returns"]).mean(0).tolist()}
        print(f"{agent}: best single skill on the {args.family} tasks {mean:.1f} ± {half:.1f} ({library.seeds} seeds)")
    out = args.out or args.library / f"best_skill_{args.family}.json"
    out.write_text(json.dumps({"provenance": metrics.provenance(sys.argv, {}), "family": args.family,
                               "tasks": family.names, "agents": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
