#!/usr/bin/env bash
# Run r4: run r3 (training/r3/) continued the same way, seed 2.
# Usage: training/train_r4.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r3 "${2:-/work/runs/r4}" 2 \
  --stage shadow --max-steps 1500 --val-every 500
