"""What a chunk's checkpoint costs the training loop: `RunCheckpoints.save` of the paper protocol's
libraries state (3 groups, 10 seeds), timed as the loop sees it (the call) and until the write is on
disk (what a save that waits would cost). Values are random: full buffers barely compress.

    python experiments/bench_save.py [--saves 6] [--gap 3] [--out /tmp/bench-save]
"""

import argparse
import json
import pathlib
import shutil
import time

import jax
import jax.numpy as jnp
import numpy as np

from sfjax import config, protocol, runner
from sfjax.checkpoints import RunCheckpoints
from sfjax.envs import reacher


def random_like(state, seed: int = 0):
    rng = np.random.default_rng(seed)
    fill = lambda x: jnp.asarray(rng.standard_normal(x.shape, np.float32).astype(x.dtype))
    floats = lambda x: not jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) and jnp.issubdtype(x.dtype, jnp.floating)
    return jax.tree.map(lambda x: fill(x) if floats(x) else x, state)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--saves", type=int, default=6)
    ap.add_argument("--gap", type=float, default=3.0, help="seconds between saves, standing in for a chunk")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("/tmp/bench-save"))
    args = ap.parse_args()
    preset = config.PRESETS["paper"]
    _, groups = protocol.libraries_program(preset.library, reacher.ENV)
    inits, _ = runner.compiled(groups)
    state = random_like(tuple(init(runner.seed_keys(preset.seeds, len(g.names))) for init, g in zip(inits, groups)))
    history = {"eval_return": np.zeros((20, 60, 40))}
    megabytes = sum(np.asarray(x).nbytes for x in jax.tree.leaves(RunCheckpoints._flat(state))) / 1e6
    shutil.rmtree(args.out, ignore_errors=True)
    ckpt = RunCheckpoints(args.out, {"bench": True})
    for i in range(1, args.saves + 1):
        start = time.perf_counter()
        ckpt.save(i, state, history)
        call_s = time.perf_counter() - start
        ckpt.manager.wait_until_finished()
        written_s = time.perf_counter() - start
        print(json.dumps({"save": i, "state_mb": round(megabytes, 1), "call_s": round(call_s, 3),
                          "written_s": round(written_s, 3), "device": jax.devices()[0].device_kind}), flush=True)
        time.sleep(args.gap)
    ckpt.close()


if __name__ == "__main__":
    main()
