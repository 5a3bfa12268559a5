"""Looking at stored runs from Python and the command line alike: ``show`` (a GIF) and ``figures``
(Figures 5 and 6), and the GIF a run draws when it ends."""

from __future__ import annotations

import pathlib
from typing import Callable, NamedTuple

import jax

from sfjax import tasks as tasks_lib
from sfjax.api._folders import stored_last
from sfjax.api.inputs import UsageError
from sfjax.config import paper_first
from sfjax.envs.base import Env
from sfjax.storage import layout, rundir
from sfjax.storage.files import read_json
from sfjax.storage.stored import Library, LibraryError, TransferAgents
from sfjax.views import show as show_lib

FIGURE_AGENTS = ("representation", "no-aux")
FIGURES_LIBRARY = ("`python -m sfjax.run library --agents representation,no-aux --d 8 --preset paper` (the paper's: "
                   "10 seeds x 100K steps, over an hour on a 2-core CPU), or for a first look without it "
                   "`python -m sfjax.run library --agents representation,no-aux --d 8` (3 seeds x 20K steps, "
                   "about 6 minutes on a 2-core CPU)")


def final_video(traces: dict, run_dir: pathlib.Path, task_set: tasks_lib.TaskSet, num_skills: int, env: Env,
                stored: Callable[[], Library | TransferAgents]) -> None:
    """show.gif of a run just finished, drawn from the episodes its final evaluation traced (seed
    0, as many agents as fit show.MAX_PANELS; ``num_skills``: the library's, for the labels); a run
    resumed with nothing left to train traced none, and its GIF comes from fresh greedy episodes of
    its stored agents (``stored()``) instead."""
    gif = layout.Run(run_dir).show_gif
    if show_lib.draw_final(traces, task_set.tasks, task_set.names, num_skills, gif, env):
        return
    drawn = stored()
    n = tasks_lib.num_tasks(drawn.tasks)
    agents = sorted(drawn.agents, key=paper_first)[: max(1, show_lib.MAX_PANELS // n)]
    show_lib.show(drawn, gif, agents, 0, list(range(min(n, show_lib.MAX_PANELS))), task_set.names)


def check_output_file(path: pathlib.Path) -> pathlib.Path:
    """``path``, once a file can be written there (UsageError before any work otherwise)."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise UsageError(f"--out {path} is a folder; name the file to write, say {path / 'show.gif'}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        rundir.check_writable(path.parent)
    except (OSError, rundir.RunDirError) as err:
        raise UsageError(f"cannot write {path}: {getattr(err, 'strerror', None) or err}")
    return path


def _tasks_of(stored: tasks_lib.Task, wanted: tasks_lib.Task, where) -> list[int]:
    """Indices in ``stored`` of every task of ``wanted``; UsageError for one it lacks."""
    rows = lambda fam: [tasks_lib.digest(jax.tree.map(lambda x: x[i], fam)) for i in range(tasks_lib.num_tasks(fam))]
    have = rows(stored)
    missing = [d for d in rows(wanted) if d not in have]
    if missing:
        raise UsageError(f"the transfer at {where} learnt no w' for {len(missing)} of the tasks asked for")
    return [have.index(d) for d in rows(wanted)]


def show(run, out: str | pathlib.Path | None = None, agents: list[str] | None = None, seed: int = 0,
         tasks: tasks_lib.Task | None = None) -> dict:
    """Greedy episodes of ``run`` as an animated GIF at ``out``: a Library's skills on their own
    tasks, or a transfer's agents (a TransferResult of ``transfer``, or TransferAgents of
    ``load_transfer``) on its tasks by GPI, only those of ``tasks`` where given. ``out`` defaults
    to show-seed<seed>.gif in the run's folder. Returns {"frames", "panels", "size", "path"}."""
    stored = getattr(run, "stored", run)  # a TransferResult holds its agents
    picked = None
    if tasks is not None:
        if not isinstance(stored, TransferAgents):
            raise UsageError("tasks other than the library's need the transfer that learnt their w' (--transfer DIR)")
        picked = _tasks_of(stored.tasks, tasks, stored.path.parent if stored.path else "the transfer")
    if out is None:
        folder = getattr(run, "path", None) if not isinstance(run, (Library, TransferAgents)) else None
        folder = folder or (stored.path.parent if stored.path is not None else None)
        if folder is None:
            raise UsageError("a run kept in memory has no folder: pass out, the GIF's path")
        out = layout.Run(folder).show_seed(seed)
    out = check_output_file(out)
    try:
        drawn = show_lib.show(stored, out, agents or None, seed, picked)
    except ValueError as err:
        raise UsageError(str(err)) from None
    return {**drawn, "path": out}


def figures_library(out: pathlib.Path | str) -> pathlib.Path:
    """The library ``figures`` draws under ``out`` unless told: library-d8 (the paper's) where it is
    there, else the library stored last (``stored_last``) of those whose run.json lists both
    FIGURE_AGENTS (the main job's library-d32), else library-d8, whose absence the figures then name."""
    out = pathlib.Path(out)
    paper = out / layout.library_name(8)
    if paper.is_dir():
        return paper

    def both(folder: pathlib.Path) -> bool:
        try:
            return set(FIGURE_AGENTS) <= set(read_json(layout.Run(folder).marker)["settings"]["agents"])
        except (ValueError, KeyError, TypeError):  # no run.json, or not a library's
            return False

    return stored_last(f for f in out.glob(layout.library_name("*")) if both(f)) or paper


class Figures(NamedTuple):
    path: pathlib.Path  # the library's figures/ folder: figure5.png, figure6.png, figures.json
    data: dict  # figures.json's data by agent


def figures(library: Library | str | pathlib.Path, seed: int = 0, env: Env | None = None) -> Figures:
    """Figures 5 and 6 of a library with and without auxiliary tasks (the paper's has d = 8; a
    Library, or its run folder, loaded in ``env``, unless given the arm it was trained on), in its
    run folder's figures/."""
    from sfjax.api._library import load_library
    from sfjax.phases.figures import make_figures

    if not isinstance(library, Library):
        try:
            library = load_library(library, env)
        except LibraryError as err:
            raise UsageError(f"{err}; the figures need a library of learnt features: {FIGURES_LIBRARY}") from None

    missing = [a for a in FIGURE_AGENTS if a not in library.params]
    if missing:
        raise UsageError(f"the library in {library.path.parent} lacks the agents {', '.join(missing)}; the figures need "
                         f"a library with and without auxiliary tasks (the paper's has d = 8): {FIGURES_LIBRARY}")
    if not 0 <= seed < library.seeds:
        raise UsageError(f"--seed must lie in [0, {library.seeds - 1}] for {library.path.parent}, got {seed}")
    run = layout.Run(library.path.parent)
    check_output_file(run.figure(5))
    return Figures(run.figures, make_figures(library, run, seed=seed))


