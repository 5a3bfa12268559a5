"""The commands that look at stored runs: show (a GIF) and figures (Figures 5 and 6), each one call
of ``sfjax.api``."""

from __future__ import annotations

from sfjax import api
from sfjax.api import _views
from sfjax.api.inputs import UsageError
from sfjax.cli.commands import transfer_tasks
from sfjax.storage import layout
from sfjax.storage.stored import LibraryError


def show_command(args) -> None:
    asked = args.family not in (None, "library") or args.goal or args.speed or args.tasks
    if asked and args.transfer is None:
        raise UsageError("tasks other than the library's need --transfer DIR, the run that learnt their w'")
    wanted = transfer_tasks(args).tasks if asked else None  # checked before anything loads
    if args.out is not None:
        _views.check_output_file(args.out)
    if args.transfer is not None:
        run = api.load_transfer(args.transfer, library=args.library)
    else:
        run = api.load_library(args.library or api.latest_library())
    drawn = api.show(run, args.out, args.agent or None, args.seed, wanted)
    print(f"show: {drawn['panels']} panels x {drawn['frames']} frames written to {drawn['path']}")


def figures_command(args) -> None:
    library_dir = args.library or args.out / layout.library_name(8)
    try:
        library = api.load_library(library_dir)
    except LibraryError as err:
        raise UsageError(f"{err}; the figures need a library of learnt features: {_views.FIGURES_LIBRARY}")
    data = api.figures(library, seed=args.seed)
    pairs = ", ".join(f"{a}: a{d['most_distant_pair'][0]}/a{d['most_distant_pair'][1]} "
                      f"{d['action_distance'][d['most_distant_pair']]:.3f}" for a, d in data.items())
    print(f"figures written to {layout.Run(library.path.parent).figures}; largest action-feature distance {pairs}")
