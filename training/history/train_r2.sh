#!/usr/bin/env bash
# The training run whose ONNX files are in resources/models/ (see its README).
# Usage: training/train_r2.sh DATASET RUN
# Each stage starts from the weights the previous one left in RUN/checkpoint.pt;
# a copy of the checkpoint before the end-to-end stage is kept as
# RUN/checkpoint-before-e2e.pt.  A stage killed half-way continues with the
# same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r2}
nc=.venv/bin/neucomp
common=(--data "$data" --out "$run" --seed 0 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage light      --max-steps 2000 --val-every 500
$nc train "${common[@]}" --stage shadow     --max-steps 1000 --val-every 500
$nc train "${common[@]}" --stage reflection --max-steps 600  --val-every 300
$nc train "${common[@]}" --stage mask       --max-steps 400  --val-every 200
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e        --max-steps 200  --val-every 100
