#!/usr/bin/env bash
# One device call: the paper protocol on a GPU, resumed where an earlier call on the same warm
# machine stopped, then the MJX step's kernel count. Wheels for mujoco/MJX come in .whl/ (or $WHEELS),
# made by experiments/device_wheels.py and carried (carry [".whl"]: git ignores it).
# Usage (on the GPU machine): SFJAX_COMMIT=<hash> experiments/gpu_protocol.sh OUT_DIR [SECONDS]
# A carried runs/protocol-paper (an earlier call's archive, unpacked) resumes after its finished
# phases; a carried runs/xla-cache.tgz seeds JAX's compilation cache, and the call returns the
# cache it leaves, so a later call on a fresh machine of the same card compiles nothing again.
# PROTOCOL_ARGS: more options of the protocol command (say --until libraries, the rest resumed elsewhere).
# So the protocol can take two calls on two machines: the first with PROTOCOL_ARGS="--until libraries",
# then its protocol-paper.tgz.* copied to runs/ and carried (23 MB; with the tree and wheels, 52 of 64 MiB).
# KERNELS=0: no kernel count after the protocol.
# SECONDS bounds the protocol (default 480); SIGTERM lets the chunk in flight finish and save, so
# the call needs a minute beyond it. Run folders come back as one archive in 15 MB parts (orbax folders nest
# deeper than the device tool returns).
set -uo pipefail
OUT=${1:?output folder}; BUDGET=${2:-480}
mkdir -p "$OUT"
WHEELS=${WHEELS:-.whl}  # mujoco, mujoco-core, mujoco-mjx, trimesh and glfw are what sfjax imports
[ -d /tmp/site/mujoco ] || pip install -q --no-index --no-deps --target /tmp/site "$WHEELS"/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
RUN=runs/protocol-paper  # ignored by git, so kept between calls on a warm machine
CACHE=$HOME/.cache/sfjax/xla
[ -f runs/xla-cache.tgz ] && mkdir -p "$CACHE" && tar -C "$CACHE" -xzf runs/xla-cache.tgz
# an earlier call's archive in parts, carried: resume after its finished phases
if [ -f runs/protocol-paper.tgz.aa ] && [ ! -d "$RUN" ]; then mkdir -p "$RUN" && cat runs/protocol-paper.tgz.* | tar -xzf - -C "$RUN"; fi
start=$(date +%s)
# JAX_LOG_COMPILES: every compile and persistent-cache hit in the log
# --progress lines: a line per chunk (steps, elapsed, rate), so a call cut short still tells the iteration time
JAX_LOG_COMPILES=1 timeout -k 60 "$BUDGET" python -m sfjax.run protocol --preset paper --out "$RUN" --resume --progress lines ${PROTOCOL_ARGS:-} \
  > "$OUT/protocol.log" 2>&1
echo "protocol: exit $?, $(( $(date +%s) - start )) s" | tee -a "$OUT/protocol.log"
grep -E "^protocol.*steps" "$OUT/protocol.log" | tail -n 3
grep --line-buffered -v -i warp "$OUT/protocol.log" | tail -n 5
ls "$RUN"/state/* 2>/dev/null | tail -n 4
# the device tool returns files of at most 16 MiB: the archive in parts (cat them to unpack)
# the libraries' parameters come back (19 MB: a resume on a fresh machine, the w' study's d = 32 library);
# the transfers' stay behind (52 MB a d = 32 transfer; PARAMS=1 brings them too)
if [ "${PARAMS:-0}" = 1 ]; then skip=(); else skip=(--exclude='./transfer-*/params'); fi
tar -C "$RUN" --exclude=./state "${skip[@]}" -czf - . | split -b 15M - "$OUT/protocol-paper.tgz."
tar -C "$CACHE" -czf /tmp/xla-cache.tgz . && [ "$(stat -c %s /tmp/xla-cache.tgz)" -lt 15000000 ] && cp /tmp/xla-cache.tgz "$OUT/"
ls -la "$OUT"
left=$(( 570 - $(date +%s) + start ))
if [ "${KERNELS:-1}" = 1 ] && [ "$left" -gt 40 ]; then  # KERNELS=0: no kernel count
  timeout "$left" python experiments/count_kernels.py --envs 10 2>&1 | grep -v -i warp | tee "$OUT/kernels.json"
fi
