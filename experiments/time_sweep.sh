#!/usr/bin/env bash
# A 4-cell sweep against 4 separate runs of its cells (one-cell sweeps, a process each), one after
# the other on this machine. The separate runs share a compilation cache, as a user's would; the
# sweep gets an empty one of its own. Usage: experiments/time_sweep.sh WORK_DIR > times.txt
set -uo pipefail
WORK=${1:?work folder}; rm -rf "$WORK"; mkdir -p "$WORK"
COMMON="--agents representation --preset quick --seeds 3 --steps 10000 --no-progress"
export JAX_COMPILATION_CACHE_DIR=$WORK/cache-separate
s0=$(date +%s.%N)
for d in 8 32; do for l in 0 0.1; do
  t0=$(date +%s.%N)
  python -m sfjax.run sweep $COMMON --set lambda_aux=$l --set d=$d --out "$WORK/separate/l$l-d$d" > "$WORK/separate-l$l-d$d.log" 2>&1
  echo "separate lambda_aux=$l d=$d rc=$? $(echo "$(date +%s.%N) - $t0" | bc) s"
done; done
echo "separate total $(echo "$(date +%s.%N) - $s0" | bc) s"
export JAX_COMPILATION_CACHE_DIR=$WORK/cache-sweep
t0=$(date +%s.%N)
python -m sfjax.run sweep $COMMON --set lambda_aux=0,0.1 --set d=8,32 --out "$WORK/sweep" > "$WORK/sweep.log" 2>&1
echo "sweep of 4 rc=$? $(echo "$(date +%s.%N) - $t0" | bc) s"
git rev-parse HEAD; nproc; lscpu | grep "Model name"
