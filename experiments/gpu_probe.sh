#!/usr/bin/env bash
# One device call: experiments/probe_iteration.py under several XLA flag settings, each in its own
# process (XLA reads its flags once), one JSON line per measurement in OUT/probe.jsonl as it finishes.
# Usage (on the GPU machine): SFJAX_COMMIT=<hash> experiments/gpu_probe.sh OUT_DIR [PLAN]
# PLAN cmdbuf: the iteration's parts under CUDA-graph settings, then 1000 seeds (session 3's run,
#   results/probe-h100.jsonl);
# PLAN compile (default): the protocol's libraries program (3 groups, 60 agents) compiled from an
#   empty cache under GEMM autotuning settings, with its iteration time; the default twice, first
#   and last, for the spread of a compile. First the env step: the closed-form arm and MJX's.
# Wheels for mujoco/MJX come in .whl/ (or $WHEELS; experiments/device_wheels.py makes them).
set -uo pipefail
OUT=${1:-probe}; PLAN=${2:-compile}; mkdir -p "$OUT"
WHEELS=${WHEELS:-.whl}
[ -d /tmp/site/mujoco ] || pip install -q --no-index --no-deps --target /tmp/site "$WHEELS"/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 JAX_ENABLE_COMPILATION_CACHE=false
nvidia-smi --query-gpu=name,driver_version,memory.used,utilization.gpu --format=csv | tee "$OUT/gpu.txt"
probe() {  # probe NAME FLAGS ARGS...
  local name=$1 flags=$2; shift 2
  echo "== $name: XLA_FLAGS=$flags" >&2
  XLA_FLAGS="$flags" timeout 200 python3 experiments/probe_iteration.py "$@" 2>&1 \
    | grep --line-buffered -v -i warp | sed -u "s/^{/{\"variant\": \"$name\", /" | tee -a "$OUT/probe.jsonl"
}
if [ "$PLAN" = cmdbuf ]; then
  CB="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"
  probe default "" --parts env env-mjx update chunk
  probe cmdbuf-off "--xla_gpu_enable_command_buffer=" --parts env update chunk
  probe cmdbuf-while "$CB" --parts env update chunk
  probe default "" --parts env update chunk --seeds 1000 --reps 500
else
  LIB=(--parts libraries --seeds 10 --reps 1000)
  probe default "" --parts env env-mjx
  probe default "" "${LIB[@]}"
  probe autotune-0 "--xla_gpu_autotune_level=0" "${LIB[@]}"
  probe no-triton-gemm "--xla_gpu_enable_triton_gemm=false" "${LIB[@]}"
  probe default-again "" "${LIB[@]}"
fi
