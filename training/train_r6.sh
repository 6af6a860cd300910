#!/usr/bin/env bash
# Run r6: r5's checkpoint (training/r5/); 3,000 light-stage steps whose batches
# each add 4 crops of the dataset's real training panoramas (--real-crops 4,
# nets/real_crops.py; the held-out panoramas stay for the real-photo check),
# then 300 end-to-end steps that keep the light net fixed; seed 4.
# Then export and evaluate on the validation split.
# Usage: training/train_r6.sh DATASET RUN
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r6}
nc=.venv/bin/neucomp
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp training/r5/checkpoint.pt training/r5/config.json "$run/"
fi
common=(--data "$data" --out "$run" --seed 4 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage light --max-steps 3000 --val-every 1000 --real-crops 4
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc export "$run" --out "$run/onnx-before-e2e" --nets light --no-real-inputs
$nc train "${common[@]}" --stage e2e   --max-steps 300  --val-every 100 --freeze light
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
