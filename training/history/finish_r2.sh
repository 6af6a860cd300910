#!/usr/bin/env bash
# After training/train_r2.sh: export the run before and after its end-to-end
# stage, evaluate both on the validation split, ship the better one (lower
# "all effects" L1 on validation) to resources/models/ and evaluate it on the
# held-out test split with the figures embedded in the ONNX metadata.
# Usage: training/finish_r2.sh DATASET RUN
set -euo pipefail
data=${1:-/work/datasets/ds1}
run=${2:-/work/runs/r2}
nc=.venv/bin/neucomp
pre=$run-before-e2e
mkdir -p "$pre"
cp "$run/config.json" "$pre/config.json"
cp "$run/checkpoint-before-e2e.pt" "$pre/checkpoint.pt"
for r in "$run" "$pre"; do
  $nc export "$r" --out "$r/onnx"
  $nc eval --data "$data" --split val --models "$r/onnx" --out "$r/onnx/eval-val" --quiet
done
best=$(.venv/bin/python - "$run" "$pre" <<'PY'
import json, sys
scores = {r: json.load(open(f"{r}/onnx/eval-val.json"))["all_effects"]["l1"] for r in sys.argv[1:]}
for r, s in scores.items():
    print(f"validation all-effects L1 {s:.5f}  {r}", file=sys.stderr)
print(min(scores, key=scores.get))
PY
)
echo "shipping $best"
$nc export "$best" --out resources/models
$nc eval --data "$data" --split test --models resources/models --embed --quiet
