#!/usr/bin/env bash
# Run r7: r6's checkpoint (training/r6/); 1,500 more shadow-net steps (true lighting,
# as in r3 and r4), then 300 end-to-end steps that keep the light net fixed; seed 5.
# The light net is r6's, unchanged. Then export and evaluate on the validation split.
# Usage: training/train_r7.sh DATASET RUN
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r7}
nc=.venv/bin/neucomp
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp training/r6/checkpoint.pt training/r6/config.json "$run/"
fi
common=(--data "$data" --out "$run" --seed 5 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage shadow --max-steps 1500 --val-every 500
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e    --max-steps 300  --val-every 100 --freeze light
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
