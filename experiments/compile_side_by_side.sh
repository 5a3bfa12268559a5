#!/usr/bin/env bash
# Compile time of two source trees side by side (a benchmark, never a test):
#   experiments/compile_side_by_side.sh OUT TREE_A [TREE_B ...]
# Each tree (a git worktree of the commit measured) runs, from an empty compilation cache each, the
# jobs of JOBS (default "protocol library"): protocol, the tiny protocol; library, the paper library
# of all four agents for one 5,000-step chunk of 1 seed; armsweep, a tiny sweep of three arms
# (gear 100, 200, 400) with its speed transfer; fastlibrary, the library job with --set fast_compile=true.
# JAX_LOG_COMPILES sums XLA's own compile times (older trees record no compile time of their own).
# Prints one line per tree and job; OUT/<tree name>/ keeps each job's log.
set -euo pipefail
out=$1; shift
python=${PYTHON:-python}
for tree in "$@"; do
  name=$(basename "$tree"); dir=$out/$name; rm -rf "$dir"; mkdir -p "$dir"
  for job in ${JOBS:-protocol library}; do
    if [ "$job" = protocol ]; then
      args=(protocol --preset tiny --progress off --out "$dir/protocol")
    elif [ "$job" = armsweep ]; then
      args=(sweep --preset tiny --seeds 2 --agents representation,reward --arm gear=100,200,400 --then transfer
            --family speed --progress off --log none --out "$dir/armsweep")
    else
      args=(library --preset paper --seeds 1 --steps 5000 --agents representation,reward,attached,no-aux --no-video
            --progress off --out "$dir/library")
      [ "$job" = fastlibrary ] && args+=(--set fast_compile=true)
    fi
    start=$(date +%s.%N)
    (cd "$dir" && PYTHONPATH=$tree JAX_LOG_COMPILES=1 JAX_COMPILATION_CACHE_DIR=$dir/cache-$job \
      "$python" -m sfjax.run "${args[@]}" > "$dir/$job.log" 2>&1)
    end=$(date +%s.%N)
    "$python" - "$dir/$job.log" "$name" "$job" "$start" "$end" <<'PY'
import re, sys
log, name, job, start, end = sys.argv[1:]
seconds = {"XLA compilation": 0.0, "tracing": 0.0, "jaxpr to MLIR module conversion": 0.0}
programs = 0
for line in open(log):
    found = re.search(r"Finished (XLA compilation|tracing|jaxpr to MLIR module conversion).*? in ([\d.e-]+) sec", line)
    if found:
        seconds[found.group(1)] += float(found.group(2))
        programs += found.group(1) == "XLA compilation"
print(f"{name:12s} {job:8s} wall {float(end) - float(start):6.1f} s; XLA compile {seconds['XLA compilation']:6.1f} s "
      f"over {programs} programs; tracing {seconds['tracing']:5.1f} s; lowering {seconds['jaxpr to MLIR module conversion']:5.1f} s")
PY
  done
done
