"""Run folders: ``claim`` takes one for a command (its lock, then --force and --resume checked
against the folder's ``run.json``: which command wrote it, with which settings, started by which
command line), and records its own; --force removes only what the command made."""

from __future__ import annotations

import fnmatch
import json
import os
import pathlib

from sfjax.storage.files import _remove, read_json, write_json
from sfjax.storage.layout import MARKER, STATE
from sfjax.storage.locks import LOCK, RunDirError, check_held, lock, unlock

def _flat(tree, path: str = "") -> dict:
    if isinstance(tree, dict):
        items = [(f"{path}.{key}" if path else str(key), sub) for key, sub in tree.items()]
    elif isinstance(tree, list):
        items = [(f"{path}[{i}]", sub) for i, sub in enumerate(tree)]
    else:
        return {path: tree}
    return {k: v for key, sub in items for k, v in _flat(sub, key).items()}


def changed(old: dict, new: dict) -> list[tuple[str, object, object]]:
    """(dotted field, old, new) for each leaf where two settings trees differ."""
    a, b = _flat(old), _flat(new)
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def differences(old: dict, new: dict, most: int = 4) -> list[str]:
    """'field: was X, now Y' for the first ``most`` leaves where two settings trees differ, and how many more."""
    diff = [f"{k}: was {a!r}, now {b!r}" for k, a, b in changed(old, new)]
    return diff[:most] + ([f"{len(diff) - most} more"] if len(diff) > most else [])


def contents(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.iterdir() if p.name != LOCK) if folder.is_dir() else []


def claim(folder: pathlib.Path, command: str, settings: dict, force: bool, resume: bool,
          owned: list[str] | None = None, finished: str | None = None, started_by: str | None = None) -> list[pathlib.Path]:
    """Take ``folder`` for ``command`` run with ``settings`` (JSON-able); returns what --force removed.

    ``owned``: glob patterns of the names the command writes inside a folder it may share with
    other files (the protocol's --out); None: the folder is the command's own, and --force empties it.
    ``finished``: the output whose presence means the run is done (a library's library/): --resume
    refuses such a folder without a checkpoint in STATE, which would train it again from zero.
    ``started_by``: the command line (or "python API") recorded beside the settings, which a
    refused resume quotes.
    """
    folder = pathlib.Path(folder)
    if force and resume:
        raise RunDirError("--force starts again and --resume continues: pass one of them")
    if folder.exists() and not folder.is_dir():
        raise RunDirError(f"{folder} is a file, not a run folder; pass a folder as --out")
    if resume and not folder.exists():
        raise RunDirError(f"nothing to resume: {folder} does not exist; drop --resume to start it")
    lock(folder)
    found = contents(folder)
    marker = read_json(folder / MARKER) if resume and (folder / MARKER).exists() else None  # DamagedFile: one line
    removed = []
    if force:
        removed = [p for p in found if owned is None or p.name == MARKER
                   or any(fnmatch.fnmatch(p.name, pattern) for pattern in owned)]
        for p in removed:
            if p.is_dir():
                unlock(p)  # a phase's folder this process wrote before (the Python API, run again)
            _remove(p)
    elif resume:
        if marker is None:
            what = "is empty" if not found else f"holds no {command} run ({MARKER} is missing)"
            hint = "drop --resume to start it" if not found else "pick another --out, or --force to start again there"
            raise RunDirError(f"nothing to resume: {folder} {what}; {hint}")
        if marker.get("command") != command:
            raise RunDirError(f"{folder} holds a {marker.get('command')} run, not a {command} run; "
                              "pick another --out, or --force to start again there")
        old, new = marker.get("settings", {}), json.loads(json.dumps(settings))
        if changed(old, new):
            by = f" (it was started by `{marker['started_by']}`)" if marker.get("started_by") else ""
            raise RunDirError(f"{folder} was started with other settings ({'; '.join(differences(old, new))}); resume "
                              f"it with the arguments it was started with{by}, or start again with --force",
                              changed(old, new))
        if finished and (folder / finished).exists() and not has_checkpoint(folder / STATE):
            raise RunDirError(f"nothing to resume: {folder} holds a finished {command} run ({finished}/) and no "
                              f"checkpoint in {STATE}/ to continue from, so it stands as it is; --force trains it again")
    elif found:
        raise RunDirError(f"run folder {folder} exists; pass --resume to continue it or --force to start again")
    check_writable(folder)
    if resume and marker.get("started_by"):
        started_by = marker["started_by"]  # the command that started the run, not the one that resumes it
    write_json(folder / MARKER, {"command": command, "settings": settings,
                                 **({"started_by": started_by} if started_by else {})})
    return removed


def drop_state(folder: pathlib.Path) -> None:
    """A finished run's training state removed: a resume would then refuse to train it again."""
    check_held(folder)
    _remove(pathlib.Path(folder) / STATE)


def state_bytes(folder: pathlib.Path) -> int:
    """The size of a run folder's training state (0 where it has none)."""
    return sum(p.stat().st_size for p in (pathlib.Path(folder) / STATE).rglob("*") if p.is_file())


def has_checkpoint(state: pathlib.Path) -> bool:
    """Whether a run's state folder holds a chunk's checkpoint (orbax names them by their step)."""
    return state.is_dir() and any(p.is_dir() and p.name.isdigit() for p in state.iterdir())


def check_writable(folder: pathlib.Path) -> None:
    """RunDirError unless a file can be created in folder (as root, permission bits tell nothing)."""
    try:
        probe = folder / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise RunDirError(f"cannot write in output folder {folder}: {err.strerror}; pick another --out") from None
