#!/usr/bin/env bash
# Run r4: run r3 (training/r3/checkpoint.pt) continued with 1,500 more shadow-net
# steps and 300 more end-to-end steps, seed 2 (new batch orders).
# Usage: training/train_r4.sh DATASET RUN
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r4}
nc=.venv/bin/neucomp
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp training/r3/checkpoint.pt training/r3/config.json "$run/"
fi
common=(--data "$data" --out "$run" --seed 2 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage shadow --max-steps 1500 --val-every 500
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e    --max-steps 300  --val-every 100
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
