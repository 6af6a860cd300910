"""The folder boundaries of SPEC §5, checked by import-linter on every import
statement (those inside functions too): the contracts are ``[tool.importlinter]``
in pyproject.toml."""
from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")   # the venv's, next to its python


def test_the_import_contracts_hold():
    assert LINT_IMPORTS.is_file(), f"{LINT_IMPORTS} is missing: import-linter is in the test extras (make setup)"
    run = subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    report = run.stdout + run.stderr
    assert run.returncode == 0, report
    names = [c["name"] for c in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
             ["contracts"]]
    assert len(names) >= 3
    for name in names:
        assert f"{name} KEPT" in report, report
    assert f"Contracts: {len(names)} kept, 0 broken." in report, report
