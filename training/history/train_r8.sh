#!/usr/bin/env bash
# Run r8: r7's checkpoint (training/r7/); 900 more reflection-stage steps (roughness
# features and reflection net with the true lighting and shadow, mask fixed to 1; the
# stage had 600 steps in r2 and its validation loss was still falling), then 300
# end-to-end steps that keep the light net fixed; seed 6.
# Usage: training/train_r8.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r7 "${2:-/work/runs/r8}" 6 \
  --stage reflection --max-steps 900 --val-every 300 -- --freeze light
