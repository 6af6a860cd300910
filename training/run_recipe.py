"""Train the networks by a recipe: the one driver of training (issue 19 item 4).

Usage::

    .venv/bin/python training/run_recipe.py training/recipes/shipped.json \\
        --data /work/datasets/ds1 --runs /work/runs [--ship-to DIR] [--only r8 r9] [--dry-run]

A recipe (``training/recipes/*.json``) is data, not a script: the dataset's
``neucomp datagen`` options (to make the dataset it was trained on: ``--make-data``),
options common to every stage, and a list of runs.  Each run names its seed, the
run it continues (``from``: its checkpoint is copied, or with ``"slim": true`` made
slim first, ``nets.slim``), and its stages (``neucomp train`` options, one list a
stage).  After its stages a run is exported to ``RUN/onnx`` and evaluated on the
validation split; at the end the recipe's ``ship`` run is exported to ``--ship-to``
(nothing is written there without it) and evaluated on the test split with the
figures embedded.

Every command is the CLI's own (``app.cli.main``), so a recipe is exactly the
commands that ``--dry-run`` prints.  A run folder's ``recipe-state.json`` records
the finished stages: rerunning the same command after a kill skips them and
continues the stage that was running with ``--resume``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

STATE = "recipe-state.json"
RECIPE_VERSION = 1


def load_recipe(path: str | Path) -> dict:
    """The recipe as a dict, checked: a clear ValueError naming the file and field."""
    p = Path(path)
    try:
        recipe = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{p}: cannot read the recipe ({exc})") from None
    if recipe.get("recipe") != RECIPE_VERSION:
        raise ValueError(f"{p}: 'recipe' must be {RECIPE_VERSION} (got {recipe.get('recipe')!r})")
    names = set()
    for k, run in enumerate(recipe.get("runs", [])):
        where = f"{p}: runs[{k}]"
        if not isinstance(run.get("name"), str) or run["name"] in names:
            raise ValueError(f"{where}.name: a new run name is needed (got {run.get('name')!r})")
        if run.get("from") is not None and run["from"] not in names:
            raise ValueError(f"{where}.from: {run['from']!r} is not an earlier run")
        if not isinstance(run.get("seed"), int):
            raise ValueError(f"{where}.seed: an integer is needed")
        if not run.get("stages") or not all(isinstance(s, list) and "--stage" in s for s in run["stages"]):
            raise ValueError(f"{where}.stages: a list of 'neucomp train' option lists, each with --stage")
        names.add(run["name"])
    if recipe.get("ship") is not None and recipe["ship"] not in names:
        raise ValueError(f"{p}: ship: {recipe['ship']!r} is not one of the runs")
    return recipe


def _state(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / STATE).read_text())
    except (OSError, ValueError):
        return {"done": [], "started": None, "exported": False}


def _save_state(run_dir: Path, state: dict) -> None:
    tmp = run_dir / (STATE + ".tmp")
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, run_dir / STATE)


def plan(recipe: dict, data: str, runs: Path, ship_to: str | None = None, only=None) -> list[tuple]:
    """Every step, in order: ``(run name or None, kind, argv)``; kind is ``prepare``,
    ``stage <k>``, ``export``, ``eval`` or ``ship``; argv a ``neucomp`` command line
    (``prepare``: ``["copy" | "slim", FROM_DIR, RUN_DIR]``)."""
    steps = []
    common = list(recipe.get("common", []))
    for run in recipe["runs"]:
        if only and run["name"] not in only:
            continue
        out = runs / run["name"]
        if run.get("from"):
            steps.append((run["name"], "prepare", ["slim" if run.get("slim") else "copy",
                                                   str(runs / run["from"]), str(out)]))
        for k, stage in enumerate(run["stages"]):
            steps.append((run["name"], f"stage {k}", ["train", "--data", data, "--out", str(out), "--seed",
                                                      str(run["seed"]), *common, "--quiet", *stage]))
        steps.append((run["name"], "export", ["export", str(out), "--out", str(out / "onnx")]))
        steps.append((run["name"], "eval", ["eval", "--data", data, "--split", "val", "--models",
                                            str(out / "onnx"), "--out", str(out / "onnx" / "eval-val"),
                                            "--quiet"]))
    if ship_to and recipe.get("ship") and (not only or recipe["ship"] in only):
        steps.append((None, "ship", ["export", str(runs / recipe["ship"]), "--out", ship_to]))
        steps.append((None, "ship", ["eval", "--data", data, "--split", "test", "--models", ship_to, "--embed",
                                     "--quiet"]))
    return steps


def _prepare(kind: str, source: Path, run_dir: Path) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    if (run_dir / "checkpoint.pt").exists():
        return                                   # a resumed run keeps its own checkpoint
    if kind == "slim":
        from nets.slim import slim_checkpoint
        slim_checkpoint(str(source / "checkpoint.pt"), str(run_dir / "checkpoint.pt"))
    else:
        shutil.copy(source / "checkpoint.pt", run_dir / "checkpoint.pt")
        if (source / "config.json").exists():
            shutil.copy(source / "config.json", run_dir / "config.json")


def execute(steps: list[tuple], runs: Path, main=None) -> None:
    """Run the steps, skipping what each run's state says is done (a stage left running
    is continued with ``--resume``)."""
    if main is None:
        from app.cli import main
    for name, kind, argv in steps:
        run_dir = runs / name if name else None
        state = _state(run_dir) if run_dir else None
        if kind == "prepare":
            _prepare(argv[0], Path(argv[1]), Path(argv[2]))
            continue
        if kind.startswith("stage"):
            k = int(kind.split()[1])
            if k in state["done"]:
                continue
            resume = state.get("started") == k
            state["started"] = k
            run_dir.mkdir(parents=True, exist_ok=True)
            _save_state(run_dir, state)
            code = main(argv + (["--resume"] if resume else []))
            if code != 0:
                raise SystemExit(f"{name} {kind}: 'neucomp {' '.join(argv)}' failed (exit {code}); rerun to resume")
            state["done"].append(k)
            state["started"] = None
            _save_state(run_dir, state)
            continue
        if kind == "export" and state.get("exported"):
            continue
        code = main(argv)
        if code != 0:
            raise SystemExit(f"{name or 'ship'} {kind}: 'neucomp {' '.join(argv)}' failed (exit {code})")
        if kind == "export":
            state["exported"] = True
            _save_state(run_dir, state)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Train the networks by a recipe (training/recipes/*.json).")
    p.add_argument("recipe", help="the recipe (JSON)")
    p.add_argument("--data", required=True, help="the dataset folder")
    p.add_argument("--runs", required=True, help="where the runs go (one folder each)")
    p.add_argument("--ship-to", help="export the recipe's shipped run here at the end (e.g. resources/models)")
    p.add_argument("--only", nargs="+", metavar="RUN", help="only these runs (their 'from' runs must exist)")
    p.add_argument("--make-data", action="store_true", help="first make the dataset with the recipe's datagen options")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = p.parse_args(argv)
    try:
        recipe = load_recipe(args.recipe)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    runs = Path(args.runs)
    steps = plan(recipe, args.data, runs, args.ship_to, args.only)
    if args.make_data:
        steps.insert(0, (None, "data", ["datagen", *recipe.get("dataset", []), "--out", args.data]))
    if args.dry_run:
        for name, kind, cmd in steps:
            prefix = f"# {name}: {kind}\n" if kind != "data" else "# the dataset\n"
            line = (f"{cmd[0]} {cmd[1]} -> {cmd[2]}" if kind == "prepare" else "neucomp " + " ".join(cmd))
            print(prefix + line)
        return 0
    execute(steps, runs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
