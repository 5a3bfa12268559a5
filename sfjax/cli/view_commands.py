"""The commands that look at stored runs: show (a GIF) and figures (Figures 5 and 6), each one call
of ``sfjax.api``."""

from __future__ import annotations

from sfjax import api
from sfjax.api.inputs import UsageError
from sfjax.cli.parser import arm_env, transfer_tasks


def show_command(args) -> None:
    asked = args.family not in (None, "library") or args.goal or args.speed or args.tasks
    if asked and args.transfer is None:
        raise UsageError("tasks other than the library's need --transfer DIR, the run that learnt their w'")
    read = args.transfer if args.transfer is not None else args.library or api.latest_library()
    env = arm_env(args, lambda: api.recorded_env(read))
    wanted = transfer_tasks(args, env or api.recorded_env(args.transfer)).tasks if asked else None  # checked before loading
    if args.transfer is not None:
        run = api.load_transfer(args.transfer, env, library=args.library)
    else:
        run = api.load_library(read, env)
    drawn = api.show(run, args.out, args.agent or None, args.seed, wanted)
    print(f"show: {drawn['panels']} panels x {drawn['frames']} frames written to {drawn['path']}")


def figures_command(args) -> None:
    library = args.library or api.figures_library(args.out)
    drawn = api.figures(library, seed=args.seed, env=arm_env(args, lambda: api.recorded_env(library)))
    pairs = ", ".join(f"{a}: a{d['most_distant_pair'][0]}/a{d['most_distant_pair'][1]} "
                      f"{d['action_distance'][d['most_distant_pair']]:.3f}" for a, d in drawn.data.items())
    print(f"figures written to {drawn.path}; largest action-feature distance {pairs}")
