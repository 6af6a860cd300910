#!/usr/bin/env bash
# Run r10 (tried, not shipped: validation "all effects" 0.00771 against r9's 0.00775; see
# resources/models/README.md): r9's checkpoint (training/r9/); 1,000 more shadow-stage
# steps, then 900 more reflection-stage steps and 300 end-to-end steps that keep the
# light net fixed; seed 8.
# Usage: training/train_r10.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r9 "${2:-/work/runs/r10}" 8 \
  --stage shadow --max-steps 1000 --val-every 500 + \
  --stage reflection --max-steps 900 --val-every 300 -- --freeze light
