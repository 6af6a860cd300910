#!/usr/bin/env bash
# Run r7: r6's checkpoint (training/r6/); 1,500 more shadow-net steps (true lighting,
# as in r3 and r4), then 300 end-to-end steps that keep the light net fixed; seed 5.
# The light net is r6's, unchanged.
# Usage: training/train_r7.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r6 "${2:-/work/runs/r7}" 5 \
  --stage shadow --max-steps 1500 --val-every 500 -- --freeze light
