"""Programs compiled ahead of time (say, in a thread from shapes alone, while another phase
trains) and picked up by the phase that runs them.

JAX's persistent compilation cache alone does not serve this: its key hashes the module's MLIR
bytecode, which came out different for a lowering in a thread and the phase's own lowering of the
same program text (seen on the CPU in 2 of 3 runs: identical text, other keys, so the phase
compiled again; not always: the tiny preset's transfers chunk later had one key in a thread, out
of it and in a new process). So the executables are kept in memory, keyed by what decides the
program: its full text (large constants included, locations left out) and the pytree of its
arguments (compared by equality: its printed form holds object ids, MJX's static contact fields
among them).
"""

from __future__ import annotations

import hashlib
import threading
from typing import Any

import jax

_READY: dict[str, list[tuple[Any, jax.stages.Compiled]]] = {}  # text digest -> [(in_tree, executable)]
_LOCK = threading.Lock()


def _digest(lowered: jax.stages.Lowered) -> str:
    text = lowered.compiler_ir("stablehlo").operation.get_asm(enable_debug_info=False, large_elements_limit=None)
    return hashlib.sha256(text.encode()).hexdigest()


def compile_ahead(fn: Any, *args) -> jax.stages.Compiled:
    """Compile the jitted ``fn`` for ``args`` (arrays or jax.ShapeDtypeStruct) and keep the
    executable for a later ``executable`` of the same program."""
    lowered = fn.lower(*args)
    compiled = lowered.compile()
    with _LOCK:
        _READY.setdefault(_digest(lowered), []).append((lowered.in_tree, compiled))
    return compiled


def executable(fn: Any, *args) -> jax.stages.Compiled:
    """The executable of the jitted ``fn`` for ``args``: the one compiled ahead for the same
    program where there is one, else compiled now (through the persistent cache, if on)."""
    lowered = fn.lower(*args)
    with _LOCK:
        if not _READY:  # nothing compiled ahead (the CPU's case): no program text to digest
            return lowered.compile()
        ready = [c for tree, c in _READY.get(_digest(lowered), []) if tree == lowered.in_tree]
    return ready[0] if ready else lowered.compile()


def run(fn: Any, *args):
    """``fn(*args)`` by its ``executable``."""
    return executable(fn, *args)(*args)


def clear() -> None:
    with _LOCK:
        _READY.clear()
