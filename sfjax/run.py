"""Command line: ``python -m sfjax.run library|transfer|protocol|sweep|show|figures ...``; ``--help`` on each lists its flags.

Every input is checked before anything compiles; a bad one ends the run with one line that
names it and exit code 2. The parser is ``sfjax.cli.parser``; the commands ``sfjax.cli.commands`` (those that
train) and ``sfjax.cli.view_commands`` (show, figures).
"""

from __future__ import annotations

import logging
import os
import pathlib
import sys

# XLA programs compiled once are kept here, so a second run of a command compiles nothing
# (JAX_COMPILATION_CACHE_DIR, where set, wins)
COMPILE_CACHE = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache") / "sfjax" / "xla"


def build_parser():
    from sfjax.cli.parser import build_parser

    return build_parser()


def use_compilation_cache() -> None:
    """JAX's persistent compilation cache in COMPILE_CACHE unless the user chose a folder. JAX reads
    JAX_COMPILATION_CACHE_DIR when it is imported, which this module's imports already did, so
    the default goes through its config."""
    import jax

    if jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", str(COMPILE_CACHE))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from sfjax.storage import signals  # standard library only: its handlers are in place before JAX loads (seconds)

    with signals.handled():
        from sfjax.storage import metrics

        metrics.running_code()  # before any work: a long run records the code it started with, not later edits
        return _main(argv)


def _main(argv: list[str]) -> int:
    from sfjax.api import inputs
    from sfjax.cli import commands, view_commands
    from sfjax.cli.parser import with_pairs_joined
    from sfjax.storage import files, rundir, signals

    commands_by_name = {"library": commands.library_command, "transfer": commands.transfer_command,
                        "protocol": commands.protocol_command, "sweep": commands.sweep_command,
                        "show": view_commands.show_command, "figures": view_commands.figures_command}
    args = build_parser().parse_args(with_pairs_joined(argv))
    args.argv = argv
    signals.resumable(args.command in ("library", "transfer", "protocol", "sweep"))
    use_compilation_cache()
    for logger in ("absl", "asyncio"):  # orbax logs each failed write's traceback, asyncio its tasks'; ours is one line
        logging.getLogger(logger).setLevel(logging.CRITICAL)
    if not getattr(sys.unraisablehook, "sfjax", False):  # once a process, though main may run many times
        sys.unraisablehook = _unraisable(sys.unraisablehook)
    from sfjax.loop.driver import Interrupted, NumericalError
    from sfjax.storage.checkpoints import CheckpointError
    from sfjax.storage.stored import LibraryError

    try:
        commands_by_name[args.command](args)
    except (inputs.InputError, LibraryError, CheckpointError, rundir.RunDirError) as err:
        print(f"sfjax: error: {err}", file=sys.stderr, flush=True)
        return 2
    except Interrupted as err:
        print(f"sfjax: {err}; continue with --resume", file=sys.stderr)
        return 130
    except NumericalError as err:
        print(f"sfjax: error: {err}", file=sys.stderr)
        return 3
    except Exception as err:
        why = files.write_failure(err)
        if why is None:
            raise
        print(f"sfjax: error: a write under {getattr(args, 'out', None) or 'the run folder'} failed: {why}; "
              "free space or pick another --out, then continue with --resume", file=sys.stderr, flush=True)
        return 2
    return 0


def _unraisable(hook):
    """sys.unraisablehook without the closed-event-loop errors of tensorstore writes still in flight
    when a failed orbax save has closed its loop, nor orbax's coroutines left unawaited when a
    damaged checkpoint's read is abandoned (pages of tracebacks after the one line that says what
    failed, or that the run fell back to the checkpoint before); every other unraisable error as before."""
    def filtered(unraisable):
        closed = isinstance(unraisable.exc_value, RuntimeError) and str(unraisable.exc_value) == "Event loop is closed"
        code = getattr(unraisable.object, "cr_code", None)
        orbax = code is not None and any(part in code.co_filename for part in ("orbax", "tensorstore"))
        if not (closed or orbax):
            hook(unraisable)

    filtered.sfjax = True
    return filtered


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # before the handlers were in place: the interpreter's first instants
        print("sfjax: interrupted while starting; nothing was run", file=sys.stderr)
        sys.exit(130)
