"""Outputs written whole: every file or folder is written under a temporary name and renamed into
place (``replaced``), so a failed write leaves the previous one whole; JSON carries a digest of
its contents, checked on read (``write_json``, ``read_json``), arrays a CRC-32 each (``digests``); a write the file system refused is
named in one line (``write_failure``)."""

from __future__ import annotations

import atexit
import contextlib
import errno
import glob
import hashlib
import json
import os
import pathlib
import re
import shutil
import time
import zlib

import numpy as np

from sfjax.storage import signals
from sfjax.storage.locks import RunDirError, check_held

_in_flight: list = []  # each write in flight's leftovers(): its temporary paths
_failed: list = []  # each failed write's leftovers(), removed again as the process ends


class WriteError(RunDirError):
    """A write the file system refused (full, read-only, a size limit), in one line."""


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
    except BaseException:
        _failed.append(leftovers)  # its writer's threads (tensorstore's) may still make files there
        _remove_failed([leftovers], FAILED_SETTLE_S)
        raise
    finally:
        _in_flight.remove(leftovers)
        for p in leftovers():
            _remove(p)


def _remove_in_flight() -> None:
    """The temporaries of writes in flight, removed: a signal ends the process before their finally."""
    for leftovers in list(_in_flight):
        for p in leftovers():
            _remove(p)


FAILED_SETTLE_S = 1.0  # how long a failed write's leftovers are watched before its error goes on


def _remove_failed(failed: list | None = None, settle_s: float = 0.0) -> None:
    """What failed writes' writers made beside their temporaries (``failed``: their leftovers();
    None: every failed write's), removed, and whatever reappears over ``settle_s``: orbax raises
    while tensorstore's threads may still be writing. Also as the process ends."""
    deadline = time.monotonic() + settle_s
    while True:
        for p in [p for leftovers in (_failed if failed is None else failed) for p in leftovers()]:
            with contextlib.suppress(OSError):
                _remove(p)
        if time.monotonic() >= deadline:
            return
        time.sleep(0.1)


signals.at_exit(_remove_in_flight)
signals.at_exit(_remove_failed)
atexit.register(_remove_failed)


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


def _dumps(obj, depth: int = 0) -> str:
    """JSON with a line per key and per row: a list of numbers or strings stays on one line."""
    pad = "\n" + " " * (depth + 1)
    if isinstance(obj, dict) and obj:
        return "{" + ",".join(f"{pad}{json.dumps(k)}: {_dumps(v, depth + 1)}" for k, v in obj.items()) + pad[:-1] + "}"
    if isinstance(obj, list) and any(isinstance(v, (dict, list)) for v in obj):
        return "[" + ",".join(pad + _dumps(v, depth + 1) for v in obj) + pad[:-1] + "]"
    return json.dumps(obj, separators=(", ", ": "))


def json_text(data: dict) -> str:
    """What ``write_json`` writes of ``data``."""
    data = json.loads(json.dumps(data))  # as it will read back: the digest is of what the file holds
    return _dumps({**data, DIGEST: json_digest(data)}) + "\n"


def write_json(path: pathlib.Path, data: dict) -> None:
    """``data`` (a dict) as JSON, with the digest of its contents that ``read_json`` checks."""
    write_text(path, json_text(data))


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


def digests(flat: dict) -> dict[str, str]:
    """CRC-32 of each array's dtype, shape and bytes, by its path."""
    def crc(x):
        x = np.ascontiguousarray(x)
        return f"{zlib.crc32(memoryview(x).cast('B'), zlib.crc32(f'{x.dtype}{x.shape}'.encode())):08x}"
    return {k: crc(v) for k, v in flat.items()}


def mismatch(flat: dict, saved: dict[str, str]) -> str | None:
    """The first array of flat whose digest is not the saved one (or is missing), or None."""
    now = digests(flat)
    return next((k for k in sorted(set(now) | set(saved)) if now.get(k) != saved.get(k)), None)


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
