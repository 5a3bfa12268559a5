"""One writer per run folder: an advisory lock held until the process ends (the kernel releases a
dead process's lock, so a stale one is simply taken), refused where another process writes the
folder or one above or below it, and checked before every write (``check_held``)."""

from __future__ import annotations

import fcntl
import os
import pathlib

LOCK = ".lock"  # the advisory lock of the folder's writer, holding its pid
NESTING = 3  # how deep run folders lie inside one another: sweep/cell/transfer-family
_held: dict[pathlib.Path, int] = {}  # folder -> the open descriptor of its lock, for the process's life


class RunDirError(ValueError):
    """A run folder this command may not write as asked; the message names what was found and the fix.
    ``fields``: for settings that differ from the run's, (dotted field, the run's value, the new value)."""

    def __init__(self, message: str, fields: list | None = None):
        super().__init__(message)
        self.fields = fields or []


def lock(folder: pathlib.Path) -> None:
    """Hold folder's lock for the rest of the process; RunDirError naming the holder if another
    process holds it, or holds a folder above or below it (a protocol's --out and its phases' folders)."""
    folder = pathlib.Path(folder).absolute()
    if folder in _held:
        return
    if folder.is_symlink() and not folder.exists():
        raise RunDirError(f"output folder {folder} is a symbolic link to {os.readlink(folder)}, which does not "
                          "exist; create that folder or pick another --out")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        raise RunDirError(f"cannot write in output folder {folder}: {err.strerror}; pick another --out") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise RunDirError(f"run folder {folder} is in use by process {holder}; wait for it to end or stop it "
                          "(kill -INT), or pick another --out")
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    _held[folder] = fd
    try:
        _check_nested(folder)
    except RunDirError:
        unlock(folder)
        raise


def _holder(lock_path: pathlib.Path) -> str | None:
    """The pid written in lock_path if another process holds that lock now, else None."""
    try:
        fd = os.open(lock_path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # released by the close below
        return None
    except BlockingIOError:
        return os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
    finally:
        os.close(fd)


def writer(folder: pathlib.Path) -> str | None:
    """The pid of the other process writing ``folder`` now, or None."""
    folder = pathlib.Path(folder).absolute()
    return None if folder in _held else _holder(folder / LOCK)


def _check_nested(folder: pathlib.Path) -> None:
    """RunDirError if another process writes a folder that holds ``folder`` or lies inside it."""
    for above in folder.parents:
        holder = writer(above)
        if holder:
            raise RunDirError(f"run folder {folder} lies inside {above}, which process {holder} is writing (a "
                              "protocol, a sweep or a run of its own); wait for it to end, or pick another --out")
    # run folders nest three deep at most (a sweep's cell's transfer): a bounded look, even under a
    # --out that holds much else
    for below in (p for depth in range(1, NESTING + 1) for p in folder.glob("*/" * depth + LOCK)):
        inner = below.parent.absolute()
        holder = writer(inner)
        if holder:
            raise RunDirError(f"run folder {folder} holds {inner}, which process {holder} is writing; wait for it "
                              "to end, or pick another --out")


def check_held(path: pathlib.Path) -> None:
    """RunDirError if a run folder this process holds, at or above ``path``, was removed or replaced
    since it was claimed (its lock is not the one held): writing on would make a folder without
    its run.json and lock, open to a second writer."""
    path = pathlib.Path(path).absolute()
    for folder, fd in _held.items():
        if folder != path and folder not in path.parents:
            continue
        try:
            same = os.stat(folder / LOCK).st_ino == os.fstat(fd).st_ino
        except OSError:
            same = False
        if not same:
            raise RunDirError(f"run folder {folder} was removed or replaced while this run wrote it; stopped "
                              "without writing there again (start the run again, with --force if the folder is back)")


def writing(folder: pathlib.Path) -> None:
    """Before a run writes its outputs into ``folder`` (its own, or a phase's inside a protocol's or
    sweep's): the folders it holds are still its own, and ``folder`` is locked for it too."""
    check_held(folder)
    lock(folder)


def unlock(folder: pathlib.Path) -> None:
    """Release folder's lock and those of the folders below it that this process holds."""
    folder = pathlib.Path(folder).absolute()
    for held in [f for f in _held if f == folder or folder in f.parents]:
        os.close(_held.pop(held))
