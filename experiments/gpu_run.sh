#!/usr/bin/env bash
# One device call: a long command (a study, a sweep) on a GPU, resumed where an earlier call on the
# same warm machine stopped. Wheels for mujoco/MJX come in .whl/ (experiments/device_wheels.py;
# carry [".whl"]). RUN_DIR (under runs/, which git ignores, so it is kept between calls on a warm
# machine) comes back as one archive in 15 MB parts, without training states and parameters
# (EXCLUDE, tar patterns; say EXCLUDE="./state */params ./library-d32/library" to keep the d = 8 library).
# Usage (on the GPU machine): SFJAX_COMMIT=<hash> experiments/gpu_run.sh OUT_DIR SECONDS RUN_DIR COMMAND...
# say: experiments/gpu_run.sh $OUT 510 runs/forcing python experiments/forcing_study.py --out runs/forcing
# SECONDS bounds the command; SIGTERM lets the chunk in flight finish and save.
set -uo pipefail
OUT=${1:?output folder}; BUDGET=${2:?seconds}; RUN=${3:?run folder}; shift 3
mkdir -p "$OUT"
[ -d /tmp/site/mujoco ] || pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=$PWD/runs/xla-cache
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
start=$(date +%s)
timeout -k 60 "$BUDGET" "$@" > "$OUT/run.log" 2>&1
echo "exit $?, $(( $(date +%s) - start )) s" | tee -a "$OUT/run.log"
grep -v -i warp "$OUT/run.log" | tail -n 25
EXCLUDE=${EXCLUDE:-./state */params */library}
set -f; tar -C "$RUN" $(for p in $EXCLUDE; do printf -- "--exclude=%s " "$p"; done) -czf - . | split -b 15M - "$OUT/run.tgz."; set +f
ls -la "$OUT"
