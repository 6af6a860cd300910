#!/usr/bin/env bash
# Continue a finished run: one stage, then 300 end-to-end steps; then export it and
# evaluate it on the validation split (how runs r3-r8 were made).
# Usage: training/continue_run.sh DATASET FROM RUN SEED STAGE-OPTION... [-- E2E-OPTION...]
#   FROM: a folder with the checkpoint.pt and config.json to start from
#   STAGE-OPTIONs: the first stage, e.g. --stage shadow --max-steps 1500 --val-every 500
#   E2E-OPTIONs: added to the end-to-end stage, e.g. --freeze light
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=$1
from=$2
run=$3
seed=$4
shift 4
stage=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do stage+=("$1"); shift; done
[ $# -gt 0 ] && shift
e2e=("$@")
nc=${NEUCOMP:-.venv/bin/neucomp}
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp "$from/checkpoint.pt" "$from/config.json" "$run/"
fi
common=(--data "$data" --out "$run" --seed "$seed" --threads 2 --val-batches 4 --quiet)
$nc train "${common[@]}" "${stage[@]}"
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e --max-steps 300 --val-every 100 "${e2e[@]}"
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
