#!/usr/bin/env bash
# One device call: the paper protocol on a GPU, resumed where an earlier call on the same warm
# machine stopped, then the MJX step's kernel count. Wheels for mujoco/MJX come in .whl/.
# Usage (on the GPU machine): SFJAX_COMMIT=<hash> experiments/gpu_protocol.sh OUT_DIR [SECONDS]
set -uo pipefail
OUT=${1:?output folder}; BUDGET=${2:-480}
mkdir -p "$OUT"
[ -d /tmp/site/mujoco ] || pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
RUN=runs/protocol-paper  # ignored by git, so kept between calls on a warm machine
start=$(date +%s)
timeout "$BUDGET" python -m sfjax.run protocol --preset paper --out "$RUN" --resume --no-progress 2>&1 \
  | grep -v -i warp | tee -a "$OUT/protocol.log"
echo "protocol call: $(( $(date +%s) - start )) s" | tee -a "$OUT/protocol.log"
ls "$RUN"/state/* 2>/dev/null | tail -n 4
mkdir -p "$OUT/protocol-paper"
tar -C "$RUN" --exclude=./state -cf - . | tar -C "$OUT/protocol-paper" -xf -  # the run folders, not the states
left=$(( 570 - $(date +%s) + start ))
if [ "$left" -gt 40 ]; then
  timeout "$left" python experiments/count_kernels.py --envs 10 2>&1 | grep -v -i warp | tee "$OUT/kernels.json"
fi
