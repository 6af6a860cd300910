#!/usr/bin/env bash
# Run r3: run r2 (training/r2/) continued with 1,500 more shadow-net steps and 300
# more end-to-end steps, seed 1 (new batch orders).
# Usage: training/train_r3.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r2 "${2:-/work/runs/r3}" 1 \
  --stage shadow --max-steps 1500 --val-every 500
