"""SIGINT and SIGTERM from the moment a command starts: never ignored, never a traceback.

``handled()`` (the command line's) routes both signals to a thread, which C code in flight (a
compile, a chunk) cannot hold up. Between a program's chunks (``chunk_loop``) the first signal
asks the loop to stop once the chunk in flight is trained and saved, and says so at once with
about how long that takes; a second signal, or one that lands anywhere else (compiling, loading,
writing outputs), ends the process at once with exit code 130 and one line saying what was
saved. Ending at once loses at most the chunk in flight: checkpoints are orbax's atomic ones and
every output is written under a temporary name and renamed into place (``sfjax.storage.rundir``).
Without ``handled()`` (the Python API), a chunk loop still turns both signals into its stop flag.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import socket
import sys
import threading
import time

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_CODE = 130


@dataclasses.dataclass
class Loop:
    """A chunk loop's side of a stop: the signals received, what is saved, the chunk in flight."""
    requested: list = dataclasses.field(default_factory=list)
    saved: str = "nothing of this phase was saved yet"
    chunk_started: float | None = None
    chunk_s: float | None = None  # the last chunk's wall time; None until one (the compile's) has run

    def chunk(self) -> None:
        """A chunk starts."""
        self.chunk_started = time.monotonic()

    def chunk_done(self) -> None:
        self.chunk_s = time.monotonic() - self.chunk_started


_watcher: dict = {"on": False, "loop": None, "received": [], "resumable": False}  # "on" while handled() is active
_at_exit: list = []  # callables run before a signal ends the process at once (os._exit skips finally blocks)


def at_exit(callback) -> None:
    """Run ``callback()`` if a signal ends the process at once: say, to remove half-written files."""
    _at_exit.append(callback)


def resumable(yes: bool) -> None:
    """Whether the command running can be continued with --resume (show and figures cannot)."""
    _watcher["resumable"] = yes


def name(signum: int) -> str:
    return signal.Signals(signum).name


def _say(text: str) -> None:
    sys.stderr.write(f"\nsfjax: {text}\n")
    sys.stderr.flush()


def _receive(signum: int) -> None:
    _watcher["received"].append(signum)
    loop = _watcher["loop"]
    if loop is not None and loop.chunk_s is not None and len(_watcher["received"]) == 1:
        loop.requested.append(signum)
        left = max(loop.chunk_s - (time.monotonic() - loop.chunk_started), 1.0)
        _say(f"{name(signum)}: stopping once the chunk in flight is trained and saved (about {left:.0f} s); "
             "send it again (Ctrl-C) to stop at once, keeping the last saved checkpoint")
        return
    saved = loop.saved if loop is not None else "outputs are written whole or not at all"
    for callback in _at_exit:
        callback()
    _say(f"stopped by {name(signum)}; {saved}" + ("; continue with --resume" if _watcher["resumable"] else ""))
    os._exit(EXIT_CODE)


@contextlib.contextmanager
def handled():
    """Route SIGINT and SIGTERM to the watcher thread for the body's duration (the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    read, write = socket.socketpair()
    write.setblocking(False)

    def watch():
        while data := read.recv(1):
            _receive(data[0])

    old_fd = signal.set_wakeup_fd(write.fileno(), warn_on_full_buffer=False)
    old = {sig: signal.signal(sig, lambda *_: None) for sig in SIGNALS}  # the wakeup fd tells the watcher
    threading.Thread(target=watch, daemon=True, name="sfjax-signals").start()
    _watcher.update(on=True, loop=None, received=[])
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        signal.set_wakeup_fd(old_fd)
        write.close()  # ends the watcher
        _watcher.update(on=False, loop=None)


@contextlib.contextmanager
def chunk_loop():
    """A Loop whose ``requested`` fills when a stop is asked for between chunks."""
    loop = Loop()
    if _watcher.get("on"):
        _watcher["loop"] = loop
        try:
            yield loop
        finally:
            _watcher["loop"] = None
        return
    if threading.current_thread() is not threading.main_thread():
        yield loop
        return
    old = {sig: signal.signal(sig, lambda signum, _: loop.requested.append(signum)) for sig in SIGNALS}
    try:
        yield loop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
