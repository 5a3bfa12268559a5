"""Compile time: measured on its own, and cut where a program runs once.

``measured()`` yields a ``CompileTime`` from JAX's monitoring events: ``seconds``, the union of
the spans JAX spends tracing, lowering and compiling programs (or loading them from its
persistent cache) while the block runs, and ``by_program``, XLA's compile or cache-load seconds
per program name. Events come from every thread, so a checkpoint written beside a chunk may add
its own small programs.

``RUN_ONCE``: the XLA options of programs a phase runs once (a group's init, the measurements,
the figures' and the GIF's episodes). LLVM at optimization level 1 compiles them about 3x
faster than the default, and their numbers are the default's bit for bit on the CPU (measured
by experiments/same_numbers.py). The chunk, run every evaluation period, keeps the default
unless its config asks for a fast compile (``Config.fast_compile``, the tiny preset's): level 1
cuts its compile by a third to half, but changes its float32 rounding and slows its steps.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses

import jax

RUN_ONCE = {"xla_backend_optimization_level": 1}
TRACE, LOWER, COMPILE = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                         "/jax/core/compile/backend_compile_duration")


@dataclasses.dataclass
class CompileTime:
    spans: list = dataclasses.field(default_factory=list)  # (start, end) of every trace, lowering and compile
    by_program: dict = dataclasses.field(default_factory=lambda: collections.defaultdict(float))

    @property
    def seconds(self) -> float:
        total, reach = 0.0, float("-inf")
        for start, end in sorted(self.spans):
            total += max(0.0, end - max(start, reach))
            reach = max(reach, end)
        return total

    def as_json(self) -> dict:
        """{"compile_s": seconds, "compiles": {program: XLA seconds}}, largest first."""
        programs = sorted(self.by_program.items(), key=lambda item: -item[1])
        return {"compile_s": round(self.seconds, 3), "compiles": {name: round(s, 3) for name, s in programs}}


@contextlib.contextmanager
def measured():
    found = CompileTime()

    def listen(event: str, start: float, end: float, **kwargs) -> None:
        if event in (TRACE, LOWER, COMPILE):
            found.spans.append((start, end))
        if event == COMPILE:
            name = str(kwargs.get("fun_name", "?"))  # "jit(chunk)"
            found.by_program[name.removeprefix("jit(").removesuffix(")")] += end - start

    jax.monitoring.register_event_time_span_listener(listen)
    try:
        yield found
    finally:
        jax.monitoring.unregister_event_time_span_listener(listen)
