#!/usr/bin/env bash
# One device call: the forcing study (experiments/forcing_study.py, the paper preset) on a GPU,
# resumed where an earlier call on the same warm machine stopped. Wheels for mujoco/MJX come in
# .whl/ (experiments/device_wheels.py; carry [".whl"]).
# Usage (on the GPU machine): SFJAX_COMMIT=<hash> experiments/gpu_forcing.sh OUT_DIR [SECONDS]
# SECONDS bounds the study (default 500); SIGTERM lets the chunk in flight finish and save. The run
# folders come back as one archive in 15 MB parts, without the training states and parameters.
set -uo pipefail
OUT=${1:?output folder}; BUDGET=${2:-500}
mkdir -p "$OUT"
[ -d /tmp/site/mujoco ] || pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=$PWD/runs/xla-cache
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
RUN=runs/forcing  # ignored by git, so kept between calls on a warm machine
start=$(date +%s)
timeout -k 60 "$BUDGET" python experiments/forcing_study.py --preset paper --out "$RUN" --progress lines \
  > "$OUT/forcing.log" 2>&1
echo "study: exit $?, $(( $(date +%s) - start )) s" | tee -a "$OUT/forcing.log"
grep -v -i warp "$OUT/forcing.log" | tail -n 25
tar -C "$RUN" --exclude=./state --exclude='./*/params' --exclude='./*/library' -czf - . | split -b 15M - "$OUT/forcing.tgz."
ls -la "$OUT"
