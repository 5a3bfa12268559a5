"""The one sequence every command that writes a run goes through: check, name, claim, run, release."""

from __future__ import annotations

import contextlib
import pathlib
import sys

from sfjax.api.inputs import UsageError
from sfjax.storage import layout, locks, metrics, rundir, stored

DEFAULT_OUT = pathlib.Path("runs")


@contextlib.contextmanager
def claimed(folder: pathlib.Path, command: str, settings: dict, force: bool, resume: bool, resume_any_code: bool,
            started_by: list[str] | None, owned: list[str] | None = None, finished: str | None = None,
            drop_state: bool = False):
    """``folder`` claimed for ``command`` (``rundir.claim``: its lock, --force and --resume checked
    against its run.json) for the body, released after; ``started_by``: the command line's arguments
    (None: the Python API), recorded. ``drop_state``: once the body succeeded, its state/ goes."""
    if resume_any_code and not resume:
        raise UsageError("--resume-any-code (resume_any_code) goes with --resume (resume)")
    try:
        removed = rundir.claim(folder, command, settings, force, resume, owned, finished,
                               "python API" if started_by is None else metrics.command_line(started_by))
    except rundir.RunDirError as err:
        if any(field == "library_digest" for field, _, _ in err.fields):
            raise UsageError(f"the library at {settings['library']} is not the one {folder} transferred from "
                             "(it was trained again or replaced since): its w' were fitted on the old library's "
                             "skills; --force starts the transfer again on this library") from None
        raise
    if removed:
        what = ", ".join(p.name for p in removed) if owned is not None else "its previous run"
        print(f"sfjax: --force removed from {folder}: {what}", file=sys.stderr, flush=True)
    try:
        yield folder
        if drop_state:
            rundir.drop_state(folder)
    finally:
        locks.unlock(folder)


def stored_last(folders) -> pathlib.Path | None:
    """Of library run folders, the one whose library was stored last, by the commit time its
    checkpoint records (no file's time, which copying or looking at a run changes); where none is
    finished, the newest unfinished one, whose loading says what to do. None for no folder."""
    def written(folder: pathlib.Path) -> tuple:
        at = stored.written_at(layout.Run(folder).library)
        return (1, at) if at is not None else (0, folder.stat().st_mtime_ns)

    return max(folders, key=written, default=None)


def latest_library(out: pathlib.Path | str = DEFAULT_OUT) -> pathlib.Path:
    """The library run folder under ``out`` whose library was stored last (``stored_last``)."""
    out = pathlib.Path(out)
    found = stored_last(out.glob(layout.library_name("*")))
    if found is None:
        raise UsageError(f"no skill library under {out}; run `python -m sfjax.run library` first or pass --library")
    return found
