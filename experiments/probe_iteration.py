"""Where one training iteration's time goes, on whatever device JAX sees (a GPU probe, not a test).

Prints one JSON line per part, in microseconds per iteration (one action of every vmapped agent):
- env: the MJX Reacher step alone, vmapped over --seeds envs;
- env-no-warmstart: the same with MuJoCo's solver warm start disabled;
- env-unrolled: the two physics substeps unrolled instead of a fori_loop;
- update: one gradient step of the representation agent alone (batch 32), vmapped over seeds;
- chunk: the whole library-phase iteration (act, step, store, sample, update), as sfjax.bench.
Run it under different XLA_FLAGS to compare compiler settings (experiments/gpu_probe.sh).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import mujoco

from sfjax import bench
from sfjax.envs import reacher


def timed(fn, *args, reps: int) -> tuple[float, float]:
    """(compile s, us per iteration) of fn(*args), which runs ``reps`` iterations."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    return compile_s, (time.perf_counter() - t0) / reps * 1e6


def env_part(n: int, reps: int, model=None, unrolled: bool = False):
    model = model or reacher.mjx_model()
    states = jax.vmap(reacher.reset)(jax.random.split(jax.random.key(0), n))
    acts = jax.random.randint(jax.random.key(1), (reps, n), 0, reacher.NUM_ACTIONS)

    def one(state, a):
        data = state.data.replace(ctrl=jnp.asarray(reacher.ACTIONS)[a])
        if unrolled:
            for _ in range(reacher.SUBSTEPS):
                data = reacher.mjx.step(model, data)
        else:
            data = jax.lax.fori_loop(0, reacher.SUBSTEPS, lambda _, d: reacher.mjx.step(model, d), data)
        return reacher.State(data, reacher.observe(data.qpos, data.qvel))

    run = lambda s, acts: jax.lax.scan(lambda s, a: (jax.vmap(one)(s, a), None), s, acts)[0].obs
    return timed(run, states, acts, reps=reps)


def no_warmstart_model():
    m = reacher.mj_model()
    m2 = mujoco.MjModel.from_xml_path(str(reacher.XML_PATH))
    m2.opt.disableflags = m.opt.disableflags | mujoco.mjtDisableBit.mjDSBL_WARMSTART
    with jax.ensure_compile_time_eval():
        return reacher.mjx.put_model(m2)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--parts", nargs="+", default=["env", "env-no-warmstart", "env-unrolled", "update", "chunk"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--reps", type=int, default=1000)
    args = parser.parse_args()
    flags = os.environ.get("XLA_FLAGS", "")
    for part in args.parts:
        if part == "env":
            c, us = env_part(args.seeds, args.reps)
        elif part == "env-no-warmstart":
            c, us = env_part(args.seeds, args.reps, model=no_warmstart_model())
        elif part == "env-unrolled":
            c, us = env_part(args.seeds, args.reps, unrolled=True)
        elif part == "update":
            c, us = 0.0, bench.update_us(args.seeds, args.reps)
        elif part == "chunk":
            rate, c, _ = bench.library_rate(args.seeds, args.reps)
            us = args.seeds / rate * 1e6
        print(json.dumps({"part": part, "seeds": args.seeds, "us_per_iteration": round(us, 1),
                          "compile_s": round(c, 1), "xla_flags": flags, "device": jax.devices()[0].device_kind}),
              flush=True)


if __name__ == "__main__":
    main()
