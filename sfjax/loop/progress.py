"""Progress displays: tqdm's bar for a terminal, or one line per evaluation period for a log file.

``progress`` arguments take a mode ("bar", "lines", "off"; True and False mean "bar" and "off"),
or a display a caller already made (the protocol's, shared by its phases).
"""

from __future__ import annotations

import argparse
import contextlib
import threading
import time

from tqdm import std
from tqdm.auto import tqdm

MODES = ("bar", "lines", "off")


class Lines(tqdm):
    """tqdm's status (steps, elapsed, ETA, rate, postfix) as a newline-ended line each time its
    count or description changes: a redirected log gets one readable line per chunk, not a
    carriage-returned bar. The rate is the last period's (smoothing=1), so the lines after a
    compile tell the steady rate at once, and the ETA follows it."""

    FORMAT = "{desc}{n_fmt}/{total_fmt} {unit}s ({percentage:.0f}%), {elapsed} elapsed, {remaining} left, {rate_fmt}{postfix}"

    def __init__(self, desc: str = "", **kwargs):
        self._shown = None
        # ": " as set_description adds it
        super().__init__(desc=f"{desc}: " if desc else "", **kwargs, bar_format=self.FORMAT, mininterval=0,
                         miniters=1, smoothing=1, leave=False)

    def display(self, msg=None, pos=None):
        if msg is not None or (self.n, self.desc) == self._shown:
            return False  # close()'s clearing, or nothing new to tell
        self._shown = (self.n, self.desc)
        self.fp.write(self.__str__() + "\n")
        self.fp.flush()
        return True


LINES_EVERY_S = 30  # a log file gets a compile line this often, not every second


@contextlib.contextmanager
def compiling(bar: tqdm, every_s: float = 1.0):
    """'compiling ..., N s' on the display while the body (a program's first call, which compiles
    it) runs, so that a wait of a minute before the first step does not look hung: the bar's
    postfix from the start, a line every LINES_EVERY_S in a log."""
    if bar.disable:
        yield
        return
    done, start = threading.Event(), time.monotonic()
    lines = isinstance(bar, Lines)

    def say():
        text = f"compiling the program: {time.monotonic() - start:.0f} s"
        if lines:
            bar.fp.write(f"{bar.desc}{text}\n")
            bar.fp.flush()
        else:
            bar.set_postfix_str(text)

    def tick():
        while not done.wait(LINES_EVERY_S if lines else every_s):
            say()

    if not lines:
        say()
    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def mode(progress: bool | str) -> str:
    """The mode a ``progress`` argument names; a clear error for anything else."""
    if isinstance(progress, bool):
        return "bar" if progress else "off"
    if progress not in MODES:
        raise ValueError(f"progress must be one of {', '.join(MODES)} (or True / False), got {progress!r}")
    return progress


def display(progress: bool | str, **kwargs) -> tqdm:
    """A display of the given mode; tqdm's keyword arguments (total, initial, desc, unit)."""
    kind = mode(progress)
    if kind == "lines":
        return Lines(**kwargs)
    return tqdm(**kwargs, disable=kind == "off", dynamic_ncols=True)


def add_flags(parser: argparse.ArgumentParser) -> None:
    """``--progress MODE`` and its short form ``--no-progress`` on a command's parser."""
    parser.add_argument("--progress", choices=MODES, default="bar",
                        help="bar: a progress bar (default); lines: a line per evaluation period, for log files; off: none")
    parser.add_argument("--no-progress", dest="progress", action="store_const", const="off",
                        help="the same as --progress off")


def is_shared(progress) -> bool:
    """Whether ``progress`` is a caller's display (advanced by the callee, closed by its maker)."""
    return isinstance(progress, std.tqdm)  # any tqdm: the auto one subclasses it
