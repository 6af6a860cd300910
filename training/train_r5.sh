#!/usr/bin/env bash
# Run r5: r4's checkpoint; the light net retrained on the coefficients alone (the light
# stage's default 40 epochs, 5,080 steps: --max-steps 6000 does not bind; seed 3), then
# 300 end-to-end steps that keep it fixed
# (--freeze light), so the shadow, roughness and reflection nets adapt to its
# estimates without the composite loss pulling the light net off the lighting.
# Then export and evaluate on the validation split.
# Usage: training/train_r5.sh DATASET RUN
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r5}
nc=.venv/bin/neucomp
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp training/r4/checkpoint.pt training/r4/config.json "$run/"
fi
common=(--data "$data" --out "$run" --seed 3 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage light --max-steps 6000 --val-every 1000
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e   --max-steps 300  --val-every 100 --freeze light
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
