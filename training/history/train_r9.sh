#!/usr/bin/env bash
# Run r9: r8's checkpoint (training/r8/) with the shadow and reflection U-Nets'
# full-resolution 3x3 convolutions (stem and last decoder convolution) turned into 1x1
# ones, their weights the sum of the taps (nets/slim.py); then 1,000 shadow-stage steps,
# 900 reflection-stage steps and 300 end-to-end steps that keep the light net fixed;
# seed 7.  The light and roughness nets' architecture is unchanged.
# Usage: training/train_r9.sh DATASET RUN
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r9}
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  ${PYTHON:-.venv/bin/python} training/slim_checkpoint.py training/r8/checkpoint.pt "$run/checkpoint.pt"
fi
exec training/continue_run.sh "$data" training/r8 "$run" 7 \
  --stage shadow --max-steps 1000 --val-every 500 + \
  --stage reflection --max-steps 900 --val-every 300 -- --freeze light
