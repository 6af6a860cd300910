#!/usr/bin/env bash
# Continue a finished run: one stage or more, then 300 end-to-end steps; then export it
# and evaluate it on the validation split (how runs r3-r10 were made).
# Usage: training/continue_run.sh DATASET FROM RUN SEED STAGE-OPTION... [+ STAGE-OPTION...]
#        [-- E2E-OPTION...]
#   FROM: a folder with the checkpoint.pt and config.json to start from (not copied when
#     RUN already has a checkpoint.pt)
#   STAGE-OPTIONs: a stage, e.g. --stage shadow --max-steps 1500 --val-every 500; a '+'
#     starts the next one
#   E2E-OPTIONs: added to the end-to-end stage, e.g. --freeze light
# A stage killed half-way continues with the same line plus --resume.
set -euo pipefail
data=$1
from=$2
run=$3
seed=$4
shift 4
stages=()   # the stages' options, one string per stage (no option contains a space)
stage=""
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
  if [ "$1" = "+" ]; then stages+=("$stage"); stage=""; else stage="$stage $1"; fi
  shift
done
stages+=("$stage")
[ $# -gt 0 ] && shift
e2e=("$@")
nc=${NEUCOMP:-.venv/bin/neucomp}
mkdir -p "$run"
if [ ! -e "$run/checkpoint.pt" ]; then
  cp "$from/checkpoint.pt" "$from/config.json" "$run/"
fi
common=(--data "$data" --out "$run" --seed "$seed" --threads 2 --val-batches 4 --quiet)
for opts in "${stages[@]}"; do
  # shellcheck disable=SC2086  # split the stage's options on purpose
  $nc train "${common[@]}" $opts
done
cp "$run/checkpoint.pt" "$run/checkpoint-before-e2e.pt"
$nc train "${common[@]}" --stage e2e --max-steps 300 --val-every 100 "${e2e[@]}"
$nc export "$run" --out "$run/onnx"
$nc eval --data "$data" --split val --models "$run/onnx" --out "$run/onnx/eval-val" --quiet
