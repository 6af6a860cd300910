#!/usr/bin/env bash
# Run r8: r7's checkpoint (training/r7/); 900 more reflection-stage steps (roughness
# features and reflection net with the true lighting and shadow, mask fixed to 1; the
# stage had 600 steps in r2 and its validation loss was still falling), then 300
# end-to-end steps that keep the light net fixed; seed 6.
# Then export and evaluate on the validation split.
# Usage: training/train_r8.sh DATASET RUN
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r8}
nc=.venv/bin/neucomp
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp training/r7/checkpoint.pt training/r7/config.json "$run/"
fi
common=(--data "$data" --out "$run" --seed 6 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage reflection --max-steps 900 --val-every 300
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e        --max-steps 300 --val-every 100 --freeze light
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
