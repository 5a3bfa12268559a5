#!/usr/bin/env bash
# One device call: the closed-form arm's env step against MJX's general step, on the same card in
# the same call, then the library rate of this tree and of an older one.
# Usage (on the GPU machine): OLD=<folder holding an older sfjax/> experiments/gpu_solver_bench.sh OUT_DIR
# PARTS (default "env kernels library") and ENVS (default "10 1000") pick what runs, in that order;
# RUNS (default "1000:3000 10:5000") the library rows' seeds:steps.
# Wheels for mujoco/MJX come in .whl/ (or $WHEELS; experiments/device_wheels.py makes them).
# Every measurement is one JSON line in OUT/solver-bench.jsonl, written as it finishes, so a call
# cut short keeps what it measured.
set -uo pipefail
OUT=${1:?output folder}; mkdir -p "$OUT"
WHEELS=${WHEELS:-.whl}
[ -d /tmp/site/mujoco ] || pip install -q --no-index --no-deps --target /tmp/site "$WHEELS"/*.whl 2>/dev/null
export PYTHONUNBUFFERED=1 COMMIT=${SFJAX_COMMIT:-unknown} ENVS=${ENVS:-10 1000}
PARTS=${PARTS:-env kernels library}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
LOG="$OUT/solver-bench.jsonl"
env_rows='
import json, os
from sfjax import bench
from sfjax.envs import reacher
for envs in map(int, os.environ["ENVS"].split()):
    for name, step in (("closed-form", reacher.step), ("mjx", reacher.mjx_step)):
        compile_s, us = bench.env_step_us(envs, repeats=5, step=step)
        print(json.dumps({"row": "env step", "step": name, "envs": envs, "us_per_action": us,
                          "compile_s": compile_s, "commit": os.environ["COMMIT"]}))
'
library_row='
import json, os, sys
from sfjax import bench
seeds, steps = int(sys.argv[1]), int(sys.argv[2])
rate, compile_s, _ = bench.library_rate(seeds, steps)
print(json.dumps({"row": "library", "tree": os.environ["TREE"], "seeds": seeds, "steps": steps,
                  "agent_steps_per_s": rate, "compile_s": compile_s}))
'
quiet() { grep --line-buffered -v -i warp | tee -a "$LOG"; }
has() { [[ " $PARTS " == *" $1 "* ]]; }
has env && PYTHONPATH=/tmp/site:$PWD timeout 150 python -c "$env_rows" 2>&1 | quiet
has kernels && PYTHONPATH=/tmp/site:$PWD timeout 60 python experiments/count_kernels.py --envs 10 2>&1 | quiet
has library && for run in ${RUNS:-1000:3000 10:5000}; do
  TREE="$COMMIT" PYTHONPATH=/tmp/site:$PWD timeout 150 python -c "$library_row" ${run/:/ } 2>&1 | quiet
  [ -n "${OLD:-}" ] && TREE="old: $OLD" PYTHONPATH=/tmp/site:$OLD timeout 150 python -c "$library_row" ${run/:/ } 2>&1 | quiet
done
