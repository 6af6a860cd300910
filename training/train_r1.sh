#!/usr/bin/env bash
# The training run whose ONNX files are in resources/models/ (see its README).
# Usage: training/train_r1.sh DATASET RUN
# Each stage starts from the weights the previous one left in RUN/checkpoint.pt.
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r1}
nc=.venv/bin/neucomp
common=(--data "$data" --out "$run" --seed 0 --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" --stage light      --max-steps 400 --val-every 100
$nc train "${common[@]}" --stage shadow     --max-steps 250 --val-every 125
$nc train "${common[@]}" --stage reflection --max-steps 150 --val-every 75
$nc train "${common[@]}" --stage mask       --max-steps 200 --val-every 100
$nc train "${common[@]}" --stage e2e        --max-steps 100 --val-every 50
