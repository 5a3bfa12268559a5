"""Run folders: one writer at a time, only what a command made is removed, outputs written whole.

A command that writes a run folder first ``claim``s it: it takes the folder's advisory lock (held
until the process ends; the kernel releases the lock of a dead process, so a stale one is simply
taken), checks --force and --resume against the folder's ``run.json`` (which command wrote it,
with which settings), and records its own. Every finished output is written under a temporary
name and renamed into place (``replaced``), so a failed write leaves the previous file whole.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import fnmatch
import glob
import hashlib
import json
import os
import pathlib
import re
import shutil

from sfjax.storage import signals

MARKER = "run.json"  # the command and settings that wrote a run folder
STATE = "state"  # a run's training state, checkpointed after every chunk
NESTING = 3  # how deep run folders lie inside one another: sweep/cell/transfer-family
LOCK = ".lock"  # the advisory lock of the folder's writer, holding its pid
_held: dict[pathlib.Path, int] = {}  # folder -> the open descriptor of its lock, for the process's life
_in_flight: list = []  # each write in flight's leftovers(): its temporary paths


class RunDirError(ValueError):
    """A run folder this command may not write as asked; the message names what was found and the fix.
    ``fields``: for settings that differ from the run's, (dotted field, the run's value, the new value)."""

    def __init__(self, message: str, fields: list | None = None):
        super().__init__(message)
        self.fields = fields or []


class WriteError(RunDirError):
    """A write the file system refused (full, read-only, a size limit), in one line."""


def run_name(d: int, tasks: str | None = None, finetune: bool = False, w_fit: str | None = None, w_lr: float | None = None,
             overrides: dict | None = None) -> str:
    """The run folder's name of a library of dimension d (no ``tasks``) or of its transfer to the
    task set named ``tasks``: the one name every command, the API and the protocol write; ``w_fit``:
    a w' fit other than the default, which the name then carries."""
    if tasks is None:
        return f"library-d{d}"
    name = f"transfer-{tasks}-d{d}" + ("-finetune" if finetune else "") + (f"-{w_fit}" if w_fit else "")
    name += f"-wlr{w_lr:g}" if w_lr is not None else ""
    return name + "".join(f"-{field}{value}" for field, value in sorted((overrides or {}).items()))


def sweep_name(fields: list[str], family: str | None = None) -> str:
    """A sweep's run folder: the fields it sweeps, and the family its cells transfer to."""
    return "sweep-" + "-".join(fields) + (f"-then-{family}" if family else "")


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


def _partial(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(f".{path.stem}.partial{path.suffix}")  # the suffix kept: writers pick a format by it


@contextlib.contextmanager
def replaced(path: pathlib.Path):
    """Yields a temporary path beside ``path`` to write the new file or folder into; on success it
    replaces ``path`` (a folder: by two renames, the old one deleted after), on failure it is removed."""
    path = pathlib.Path(path)
    check_held(path)
    tmp = _partial(path)
    # the temporary path and what its writer made beside it (orbax: a folder of its own, renamed onto it)
    leftovers = lambda: [tmp, *tmp.parent.glob(f"{glob.escape(tmp.name)}.*")]
    for p in leftovers():
        _remove(p)
    _in_flight.append(leftovers)
    try:
        yield tmp
        if tmp.is_dir():
            old = path.with_name(f".{path.name}.old")
            _remove(old)
            if path.exists():
                path.rename(old)
            tmp.rename(path)
            _remove(old)
        else:
            os.replace(tmp, path)
    finally:
        _in_flight.remove(leftovers)
        for p in leftovers():
            _remove(p)


def _remove_in_flight() -> None:
    """The temporaries of writes in flight, removed: a signal ends the process before their finally."""
    for leftovers in list(_in_flight):
        for p in leftovers():
            _remove(p)


signals.at_exit(_remove_in_flight)


def _remove(path: pathlib.Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def write_text(path: pathlib.Path, text: str) -> None:
    with replaced(path) as tmp:
        tmp.write_text(text)


DIGEST = "digest"  # the key of a JSON file's digest of the rest of its contents
MIGRATE = "experiments/migrate_results.py"  # rewrites files of older sfjax in today's formats


class DamagedFile(RunDirError):
    """A JSON file read back that is not as it was written: not JSON, or unlike its digest."""


def json_digest(data: dict) -> str:
    body = {k: v for k, v in data.items() if k != DIGEST}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def write_json(path: pathlib.Path, data: dict) -> None:
    """``data`` (a dict) as JSON, with the digest of its contents that ``read_json`` checks."""
    data = json.loads(json.dumps(data))  # as it will read back: the digest is of what the file holds
    write_text(path, json.dumps({**data, DIGEST: json_digest(data)}, indent=1))


def read_json(path: pathlib.Path) -> dict:
    """A file ``write_json`` wrote, without its digest; DamagedFile in one line if it is unreadable,
    not JSON, or unlike its digest (a flipped bit, an edit, a truncation)."""
    path = pathlib.Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise DamagedFile(f"cannot read {path}: {err.strerror}") from None
    except ValueError as err:
        raise DamagedFile(f"{path} is damaged: not valid JSON ({err}); restore a copy, or run again with --force") from None
    if not isinstance(data, dict) or DIGEST not in data:
        raise DamagedFile(f"{path} has no digest of its contents (written by older sfjax, or damaged): "
                          f"`python {MIGRATE} FOLDER` rewrites a run folder of older sfjax in today's formats")
    if data[DIGEST] != json_digest(data):
        raise DamagedFile(f"{path} is damaged: its contents do not match the digest written with them; restore "
                          "a copy, or run again with --force")
    return {k: v for k, v in data.items() if k != DIGEST}


# errors of a write that could not complete: the message a user can act on, by errno
WRITE_ERRORS = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "disk quota exceeded",
                errno.EFBIG: "file too large for this system's limit", errno.EROFS: "read-only file system",
                errno.EACCES: "permission denied"}


def write_failure(err: BaseException) -> str | None:
    """What failed, if err (or an error it came from) is a write the file system refused; orbax's
    tensorstore reports those as a ValueError that carries the OS error code in its text."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        code = getattr(err, "errno", None) if isinstance(err, OSError) else None
        if code is None:
            match = re.search(r"os_error_code='?(\d+)", str(err))
            code = int(match.group(1)) if match else None
        if code in WRITE_ERRORS:
            return WRITE_ERRORS[code]
        err = err.__cause__ or err.__context__
    return None
