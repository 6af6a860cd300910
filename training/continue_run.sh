#!/usr/bin/env bash
# Continue a finished run with 1,500 more shadow-net steps and 300 more end-to-end
# steps (how runs r3 and r4 were made), then export it and evaluate it on the
# validation split.
# Usage: training/continue_run.sh DATASET FROM RUN SEED
#   FROM: a folder with the checkpoint.pt and config.json to start from
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=$1
from=$2
run=$3
seed=$4
nc=.venv/bin/neucomp
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp "$from/checkpoint.pt" "$from/config.json" "$run/"
fi
common=(--data "$data" --out "$run" --seed "$seed" --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage shadow --max-steps 1500 --val-every 500
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e    --max-steps 300  --val-every 100
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
