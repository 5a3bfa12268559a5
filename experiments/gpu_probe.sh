#!/usr/bin/env bash
# One device call: the iteration probe under several XLA flag settings, then sfjax.bench.
# Usage (on the GPU machine): experiments/gpu_probe.sh OUT_DIR
set -uo pipefail
OUT=${1:-probe}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
nvidia-smi --query-gpu=name,driver_version,memory.used,utilization.gpu --format=csv | tee "$OUT/gpu.txt"
probe() {  # probe NAME FLAGS PARTS...
  local name=$1 flags=$2; shift 2
  XLA_FLAGS="$flags" timeout 200 python3 experiments/probe_iteration.py --parts "$@" 2>&1 \
    | grep -v warp | tee -a "$OUT/probe.jsonl"
}
CB="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"
probe default "" env env-no-warmstart env-unrolled update chunk
probe cmdbuf-off "--xla_gpu_enable_command_buffer=" env update chunk
probe cmdbuf-while "$CB" env env-unrolled update chunk
python3 experiments/probe_iteration.py --parts env update chunk --seeds 1000 --reps 500 2>&1 | grep -v warp | tee -a "$OUT/probe.jsonl"
