#!/usr/bin/env bash
# Run r10 (tried, not shipped: validation "all effects" 0.00771 against r9's 0.00775; see
# resources/models/README.md): r9's checkpoint (training/r9/); 1,000 more shadow-stage steps, then 900 more
# reflection-stage steps and 300 end-to-end steps that keep the light net fixed; seed 8.
# Usage: training/train_r10.sh DATASET RUN
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r10}
nc=${NEUCOMP:-.venv/bin/neucomp}
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp training/r9/checkpoint.pt training/r9/config.json "$run/"
fi
if [ ! -e "$run/checkpoint-after-shadow.pt" ]; then
  $nc train --data "$data" --out "$run" --seed 8 --threads 2 --val-batches 4 --quiet \
    --stage shadow --max-steps 1000 --val-every 500
  cp "$run/checkpoint.pt" "$run/checkpoint-after-shadow.pt"
fi
exec training/continue_run.sh "$data" training/r9 "$run" 8 \
  --stage reflection --max-steps 900 --val-every 300 -- --freeze light
