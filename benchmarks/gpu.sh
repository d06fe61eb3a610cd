#!/usr/bin/env bash
# The speed benchmarks on a CUDA GPU, for a user who has one.
#
#   bash benchmarks/gpu.sh [OUT_DIR]        # default: gpu-bench/
#
# Runs, each writing JSON lines under OUT_DIR (the GPU's name is on every line):
#   1. bench_sampling.py --device cuda: float32 vs diffusers float32, the fastest accurate of
#      bfloat16/float16 vs diffusers autocast to the same precision (both are probed and their
#      accuracy and forward time printed), DPM-Solver++ 2M vs diffusers' at the same steps, and
#      the default sampling end to end vs diffusers' DDIM-50 float32;
#   2. bench_song.py --device cuda with sampling.precision float32, bfloat16 and float16;
#   3. the training smoke (cc-motiongen train --smoke) on CUDA with AMP (training.precision
#      bfloat16, then float16 with its loss scaling), on a small built-in corpus.
# No GPU figure of the project exists yet: nothing here has run on a GPU in the project's CI.
set -euo pipefail

OUT="${1:-gpu-bench}"
PY="${PYTHON:-python}"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
mkdir -p "$OUT"

if ! "$PY" -c 'import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)'; then
    echo "no CUDA device visible to torch: nothing to run" >&2
    exit 1
fi
"$PY" -c 'import torch; print(torch.cuda.get_device_name(0))' | tee "$OUT/gpu.txt"

"$PY" "$HERE/bench_sampling.py" --device cuda --repeats 5 | tee "$OUT/sampling.jsonl"

: > "$OUT/song.jsonl"
for precision in float32 bfloat16 float16; do
    "$PY" "$HERE/bench_song.py" --device cuda --precision "$precision" | tee -a "$OUT/song.jsonl"
done

CORPUS="$OUT/corpus"
[ -d "$CORPUS" ] || cc-motiongen synth-data --out "$CORPUS" --tracks 4
for precision in bfloat16 float16; do
    rm -rf "$OUT/smoke-$precision"
    start=$SECONDS
    CCMG_DEVICE=cuda CCMG_TRAINING__PRECISION="$precision" \
        cc-motiongen train --data "$CORPUS" --out "$OUT/smoke-$precision" --smoke 2>&1 \
        | tail -n 3 | tee -a "$OUT/train.txt"
    echo "{\"smoke\": \"$precision\", \"wall_s\": $((SECONDS - start))}" | tee -a "$OUT/train.txt"
done
echo "wrote $OUT/{gpu.txt,sampling.jsonl,song.jsonl,train.txt}"
