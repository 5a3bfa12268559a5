"""Where one training iteration's time goes, on whatever device JAX sees (a GPU probe, not a test).

Prints one JSON line per part, in microseconds per iteration (one action of every vmapped agent):
- env: the Reacher step (the closed-form arm) alone, vmapped over --seeds envs;
- env-mjx: the same through MJX's general step (reacher.mjx_step), the reference;
- update: one gradient step of the representation agent alone (batch 32), vmapped over seeds;
- chunk: the whole library-phase iteration (act, step, store, sample, update), as sfjax.bench;
- chunk-split: chunks of --reps and 2 x --reps steps, each ending in one greedy evaluation, so
  that their difference splits the iteration without evaluation from the evaluation's own cost;
- libraries: the paper protocol's libraries program (6 agents x --seeds seeds in 3 groups, one
  batched env step), a chunk of --reps steps and its evaluation: its lowering and XLA compile
  timed apart (from an empty cache, unless JAX's persistent cache is on), and the iteration
  (the evaluation's cost spread over the chunk).
Run it under different XLA_FLAGS to compare compiler settings (experiments/gpu_probe.sh).
"""

from __future__ import annotations

import argparse
import json
import os

import jax

from sfjax import bench, config, metrics, protocol
from sfjax.envs import reacher


def chunk_rate(seeds: int, steps: int, stamp: dict) -> tuple[float, float, dict]:
    """bench.library_rate, printed as soon as measured (a call cut short keeps the first chunk)."""
    rate, c, memory = bench.library_rate(seeds, steps)
    print(json.dumps({"part": "chunk", "seeds": seeds, "steps": steps, "chunk_s": round(seeds * steps / rate, 3),
                      "compile_s": round(c, 1), **stamp}), flush=True)
    return rate, c, memory


def libraries(seeds: int, steps: int, stamp: dict) -> tuple[float, float]:
    """(compile s, us per iteration) of the protocol's libraries program, a chunk of ``steps``."""
    library = {**config.PRESETS["paper"].library, "steps": 2 * steps, "eval_every": steps, "learning_starts": 0}
    _, groups = protocol.libraries_program(library, reacher.ENV)
    chunk_s, lower_s, compile_s, _ = bench.chunk_timing(groups, seeds)
    print(json.dumps({"part": "libraries-compile", "seeds": seeds, "groups": len(groups), "lower_s": round(lower_s, 1),
                      "compile_s": round(compile_s, 1), **stamp}), flush=True)
    return lower_s + compile_s, chunk_s / steps * 1e6


PARTS = ("env", "env-mjx", "update", "chunk", "chunk-split", "libraries")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--parts", nargs="+", default=list(PARTS[:-2]), choices=PARTS)  # chunk-split and libraries on demand
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--reps", type=int, default=1000)
    args = parser.parse_args()
    flags = os.environ.get("XLA_FLAGS", "")
    stamp = {"device": jax.devices()[0].device_kind, "commit": metrics.commit()}  # on every line
    for part in args.parts:
        if part == "env":
            c, us = bench.env_step_us(args.seeds, args.reps)
        elif part == "env-mjx":
            c, us = bench.env_step_us(args.seeds, args.reps, step=reacher.mjx_step)
        elif part == "update":
            c, us = 0.0, bench.update_us(args.seeds, args.reps)
        elif part == "chunk":
            rate, c, _ = bench.library_rate(args.seeds, args.reps)
            us = args.seeds / rate * 1e6
        elif part == "chunk-split":
            (rate, c, _), (rate2, c2, _) = (chunk_rate(args.seeds, n, stamp) for n in (args.reps, 2 * args.reps))
            short_s, long_s = args.seeds * args.reps / rate, 2 * args.seeds * args.reps / rate2  # wall of each chunk
            c, us = c + c2, (long_s - short_s) / args.reps * 1e6
            print(json.dumps({"part": "evaluation", "seeds": args.seeds,
                              "ms_per_evaluation": round((2 * short_s - long_s) * 1e3, 1), **stamp}), flush=True)
        elif part == "libraries":
            c, us = libraries(args.seeds, args.reps, stamp)
        print(json.dumps({"part": part, "seeds": args.seeds, "us_per_iteration": round(us, 1),
                          "compile_s": round(c, 1), "xla_flags": flags, **stamp}), flush=True)


if __name__ == "__main__":
    main()
