#!/usr/bin/env bash
# The paper's whole protocol (issue 8): libraries at d = 32 (all agents) and d = 8 (with and
# without auxiliary tasks), then goal and speed transfer of each. Phases that do not depend on
# each other run as concurrent processes: one phase alone leaves a GPU mostly idle (it is
# latency-bound), so they share it. Logs and timings go to $RUNS/*.log.
# Usage: experiments/protocol.sh [RUNS_DIR] [extra flags for every command, e.g. --preset paper]
set -uo pipefail
RUNS=${1:-runs}; shift || true
FLAGS=("$@")
mkdir -p "$RUNS"
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # several processes share one GPU
sf() {
  local log=$1 t0; shift; t0=$(date +%s)
  python3 -m sfjax.run "$@" --out "$RUNS" --no-progress --force "${FLAGS[@]}" >"$RUNS/$log.log" 2>&1
  echo "$log: exit $?, wall $(( $(date +%s) - t0 )) s" | tee -a "$RUNS/$log.log"
}
start=$(date +%s)
sf library-d32 library --agents all --d 32 &
sf library-d8 library --agents representation,no-aux --d 8 &
wait
echo "libraries done after $(( $(date +%s) - start )) s"
sf transfer-goal-d32 transfer --family goal --library "$RUNS/library-d32" &
sf transfer-speed-d32 transfer --family speed --library "$RUNS/library-d32" &
sf transfer-speed-d8 transfer --family speed --library "$RUNS/library-d8" &
python3 -m sfjax.run figures --library "$RUNS/library-d8" >"$RUNS/figures.log" 2>&1 &
wait
echo "protocol done after $(( $(date +%s) - start )) s"
tail -n 3 "$RUNS"/*.log
