#!/usr/bin/env bash
# Run r6: r5's checkpoint (training/r5/); 3,000 light-stage steps whose batches each add
# 4 crops of the dataset's real training panoramas (--real-crops 4, nets/real_crops.py;
# the held-out panoramas stay for the real-photo check), then 300 end-to-end steps that
# keep the light net fixed; seed 4.
# As run, the light net alone was also exported before the end-to-end stage (figures
# only; the shipped files do not depend on it):
#   neucomp export RUN --out RUN/onnx-before-e2e --nets light --no-real-inputs
# Usage: training/train_r6.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r5 "${2:-/work/runs/r6}" 4 \
  --stage light --max-steps 3000 --val-every 1000 --real-crops 4 -- --freeze light
