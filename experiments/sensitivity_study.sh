#!/usr/bin/env bash
# The speed-transfer claim's sensitivity (representation against reward features): the
# representation agent over lambda_aux in {0, 0.1, 1} x d in {8, 32}, each cell's library then
# transferred to the speed tasks, all in one program (`sweep`), and beside it the reward agent's
# library and speed transfer (its features have neither lambda_aux nor d, so it trains once).
# 10 seeds, the paper's steps. Rerun the same command after an interruption: a finished step is
# skipped, the one in flight resumes from its last checkpoint.
# The table of every cell against the reward agent: OUT/SENSITIVITY.md (experiments/sensitivity_table.py).
# Usage: experiments/sensitivity_study.sh OUT [--progress lines]
set -euo pipefail
OUT=${1:?output folder}; shift
SWEEP=$OUT/sweep-lambda_aux-d-then-speed
resume() { [ -d "$1" ] && echo --resume || true; }
[ -f "$SWEEP/sweep.csv" ] || python -m sfjax.run sweep --agents representation --set lambda_aux=0,0.1,1 --set d=8,32 \
    --preset paper --then transfer --family speed --out "$OUT" "$@" $(resume "$SWEEP")
[ -f "$OUT/library-d32/metrics.json" ] || python -m sfjax.run library --agents reward --preset paper --out "$OUT" \
    --no-video "$@" $(resume "$OUT/library-d32")
[ -f "$OUT/transfer-speed-d32/metrics.json" ] || python -m sfjax.run transfer --family speed --library "$OUT/library-d32" \
    --preset paper --out "$OUT" --no-video "$@" $(resume "$OUT/transfer-speed-d32")
python experiments/sensitivity_table.py "$OUT"
