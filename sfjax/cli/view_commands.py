"""The commands that look at stored runs: show (a GIF) and figures (Figures 5 and 6)."""

from __future__ import annotations

import pathlib

from sfjax import tasks
from sfjax.cli.commands import latest_library, transfer_tasks, UsageError
from sfjax.cli.parser import DEFAULT_OUT
from sfjax.envs import reacher
from sfjax.storage import rundir


def show_command(args) -> None:
    from sfjax.phases.transfer import load_transferred
    from sfjax.storage import stored
    from sfjax.views.show import show

    picked = None
    asked = args.family not in (None, "library") or args.goal or args.speed or args.tasks
    if asked and args.transfer is None:
        raise UsageError("tasks other than the library's need --transfer DIR, the run that learnt their w'")
    wanted = transfer_tasks(args).tasks if asked else None  # checked before anything loads
    if args.transfer is not None:
        agents = load_transferred(args.transfer, reacher.ENV, args.library)
        picked = None if wanted is None else _tasks_of(agents.tasks, wanted, args.transfer)
    else:
        agents = stored.run_library(args.library or latest_library(DEFAULT_OUT), reacher.ENV)
    path = args.out or (args.transfer or agents.path.parent) / f"show-seed{args.seed}.gif"
    _check_output_file(path)
    try:
        drawn = show(agents, path, args.agent or None, args.seed, picked)
    except ValueError as err:
        raise UsageError(str(err))
    print(f"show: {drawn['panels']} panels x {drawn['frames']} frames written to {path}")


def _check_output_file(path: pathlib.Path) -> None:
    """UsageError, before any work, unless a file can be written at path."""
    if path.is_dir():
        raise UsageError(f"--out {path} is a folder; name the file to write, say {path / 'show.gif'}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        rundir.check_writable(path.parent)
    except (OSError, rundir.RunDirError) as err:
        raise UsageError(f"cannot write {path}: {getattr(err, 'strerror', None) or err}")


def _tasks_of(stored, wanted, where) -> list[int]:
    """Indices in ``stored`` of every task of ``wanted``; UsageError for one it lacks."""
    import jax

    rows = lambda fam: [tasks.digest(jax.tree.map(lambda x: x[i], fam)) for i in range(tasks.num_tasks(fam))]
    have = rows(stored)
    missing = [d for d in rows(wanted) if d not in have]
    if missing:
        raise UsageError(f"the transfer at {where} learnt no w' for {len(missing)} of the tasks asked for")
    return [have.index(d) for d in rows(wanted)]


FIGURES_LIBRARY = ("`python -m sfjax.run library --agents representation,no-aux --d 8 --preset paper` (the paper's: "
                   "10 seeds x 100K steps, over an hour on a 2-core CPU), or for a first look without it "
                   "`python -m sfjax.run library --agents representation,no-aux --d 8` (3 seeds x 20K steps, "
                   "about 6 minutes on a 2-core CPU)")


def figures_command(args) -> None:
    library_dir = args.library or args.out / "library-d8"
    from sfjax.storage import stored

    try:
        library = stored.run_library(library_dir, reacher.ENV)
    except stored.LibraryError as err:
        raise UsageError(f"{err}; the figures need a library of learnt features: {FIGURES_LIBRARY}")
    missing = [a for a in ("representation", "no-aux") if a not in library.params]
    if missing:
        raise UsageError(f"the library in {library_dir} lacks the agents {', '.join(missing)}; the figures need a library "
                         f"with and without auxiliary tasks (the paper's has d = 8): {FIGURES_LIBRARY}")
    if not 0 <= args.seed < library.seeds:
        raise UsageError(f"--seed must lie in [0, {library.seeds - 1}] for {library_dir}, got {args.seed}")
    _check_output_file(library_dir / "figures" / "figure5.png")
    from sfjax.views.figures import make_figures

    data = make_figures(library, library_dir / "figures", seed=args.seed)
    pairs = ", ".join(f"{a}: a{d['most_distant_pair'][0]}/a{d['most_distant_pair'][1]} "
                      f"{d['action_distance'][d['most_distant_pair']]:.3f}" for a, d in data.items())
    print(f"figures written to {library_dir / 'figures'}; largest action-feature distance {pairs}")
