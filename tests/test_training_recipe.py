"""Training as configuration (issue 19 item 4): training/recipes/shipped.json is the
shipped networks' recipe, and training/run_recipe.py runs a recipe.

The shipped recipe is checked against the commands of the shell drivers that made
runs r2 to r9 (kept in training/history/, written out again here as the record), and
a tiny recipe really trains, exports, evaluates, ships, and resumes after a kill."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "training"))
import run_recipe  # noqa: E402

COMMON = "--threads 2 --val-batches 4 --quiet"
#: The train lines of training/history/train_r2.sh … train_r9.sh (continue_run.sh adds
#: "--stage e2e --max-steps 300 --val-every 100" and the e2e options after each run's stages).
E2E = "--stage e2e --max-steps 300 --val-every 100"
HISTORY = {
    "r2": (0, None, ["--stage light --max-steps 2000 --val-every 500", "--stage shadow --max-steps 1000 --val-every 500",
                     "--stage reflection --max-steps 600 --val-every 300", "--stage mask --max-steps 400 --val-every 200",
                     "--stage e2e --max-steps 200 --val-every 100"]),
    "r3": (1, "copy r2", ["--stage shadow --max-steps 1500 --val-every 500", E2E]),
    "r4": (2, "copy r3", ["--stage shadow --max-steps 1500 --val-every 500", E2E]),
    "r5": (3, "copy r4", ["--stage light --max-steps 6000 --val-every 1000", E2E + " --freeze light"]),
    "r6": (4, "copy r5", ["--stage light --max-steps 3000 --val-every 1000 --real-crops 4", E2E + " --freeze light"]),
    "r7": (5, "copy r6", ["--stage shadow --max-steps 1500 --val-every 500", E2E + " --freeze light"]),
    "r8": (6, "copy r7", ["--stage reflection --max-steps 900 --val-every 300", E2E + " --freeze light"]),
    "r9": (7, "slim r8", ["--stage shadow --max-steps 1000 --val-every 500",
                          "--stage reflection --max-steps 900 --val-every 300", E2E + " --freeze light"]),
}


def test_the_shipped_recipe_is_the_history():
    recipe = run_recipe.load_recipe(ROOT / "training/recipes/shipped.json")
    steps = run_recipe.plan(recipe, "D", Path("R"), ship_to="M")
    want = []
    for name, (seed, prepare, stages) in HISTORY.items():
        if prepare:
            kind, source = prepare.split()
            want.append((name, "prepare", [kind, f"R/{source}", f"R/{name}"]))
        for k, stage in enumerate(stages):
            want.append((name, f"stage {k}", f"train --data D --out R/{name} --seed {seed} {COMMON} {stage}".split()))
        want.append((name, "export", f"export R/{name} --out R/{name}/onnx".split()))
        want.append((name, "eval", f"eval --data D --split val --models R/{name}/onnx --out R/{name}/onnx/eval-val "
                                   f"--quiet".split()))
    want += [(None, "ship", "export R/r9 --out M".split()),
             (None, "ship", "eval --data D --split test --models M --embed --quiet".split())]
    assert steps == want
    assert recipe["dataset"] == "--count 2700 --res 128 --spp 64 --seed 1 --split 0.78 0.08 0.14".split()


def test_a_bad_recipe_is_named(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"recipe": 1, "runs": [{"name": "a", "seed": 0, "from": "z",
                                                      "stages": [["--stage", "light"]]}]}))
    with pytest.raises(ValueError, match=r"bad.json: runs\[0\].from: 'z' is not an earlier run"):
        run_recipe.load_recipe(bad)
    assert run_recipe.main([str(bad), "--data", "d", "--runs", "r", "--dry-run"]) == 2


@pytest.mark.slow
def test_a_tiny_recipe_trains_ships_and_resumes(tmp_path):
    from test_nets_support import make_tiny_dataset
    from app.cli import main as cli_main
    data = tmp_path / "data"
    make_tiny_dataset(data)
    recipe = {"recipe": 1, "name": "tiny", "common": ["--threads", "1", "--batch-size", "2"],
              "runs": [{"name": "a", "seed": 0, "stages": [["--stage", "shadow", "--max-steps", "2"]]},
                       {"name": "b", "from": "a", "seed": 1, "stages": [["--stage", "reflection", "--max-steps", "2"],
                                                                       ["--stage", "e2e", "--max-steps", "1"]]}],
              "ship": "b"}
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(recipe))
    runs, ship = tmp_path / "runs", tmp_path / "models"
    calls = []

    def main(argv):                       # the real CLI, its calls recorded
        calls.append(list(argv))
        return cli_main(argv)

    steps = run_recipe.plan(run_recipe.load_recipe(path), str(data), runs, str(ship))
    run_recipe.execute(steps, runs, main=main)
    for name in ("a", "b"):
        assert (runs / name / "checkpoint.pt").is_file() and (runs / name / "onnx" / "shadow.onnx").is_file()
        assert (runs / name / "onnx" / "eval-val.json").is_file()
        assert run_recipe._state(runs / name)["done"] == list(range(len(recipe["runs"][name == "b"]["stages"])))
    assert (ship / "reflection.onnx").is_file()
    # Rerun: every stage and export is skipped (the evaluations run again: they only read).
    before = len(calls)
    run_recipe.execute(steps, runs, main=main)
    assert [c[0] for c in calls[before:]] == ["eval", "eval", "export", "eval"]
    # A kill in b's second stage: the rerun resumes that stage and only it.
    state = run_recipe._state(runs / "b")
    state["done"], state["started"], state["exported"] = [0], 1, False
    run_recipe._save_state(runs / "b", state)
    before = len(calls)
    run_recipe.execute(steps, runs, main=main)
    trains = [c for c in calls[before:] if c[0] == "train"]
    assert len(trains) == 1 and trains[0][-1] == "--resume" and "e2e" in trains[0]
