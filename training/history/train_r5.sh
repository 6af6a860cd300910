#!/usr/bin/env bash
# Run r5: r4's checkpoint; the light net retrained on the coefficients alone (the light
# stage's default 40 epochs, 5,080 steps: --max-steps 6000 does not bind; seed 3), then
# 300 end-to-end steps that keep it fixed (--freeze light), so the shadow, roughness and
# reflection nets adapt to its estimates without the composite loss pulling the light
# net off the lighting.
# Usage: training/train_r5.sh DATASET RUN
set -euo pipefail
exec training/continue_run.sh "${1:-/work/datasets/ds1}" training/r4 "${2:-/work/runs/r5}" 3 \
  --stage light --max-steps 6000 --val-every 1000 -- --freeze light
