"""docs/nodes.md is generated from the node schemas (``neucomp nodes --markdown
--builtin``) and must be current: a changed port, parameter, range, unit or
description fails this test until ``make docs`` is run."""
from __future__ import annotations

import difflib
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "nodes.md"


def _generated() -> str:
    env = dict(os.environ, NEUCOMP_NO_PLUGINS="1")
    r = subprocess.run([sys.executable, "-m", "app.cli", "nodes", "--markdown", "--builtin"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_docs_nodes_md_is_current():
    want, have = _generated(), DOC.read_text(encoding="utf-8")
    diff = "".join(difflib.unified_diff(have.splitlines(True), want.splitlines(True), "docs/nodes.md",
                                        "neucomp nodes --markdown --builtin", n=1))
    assert have == want, f"docs/nodes.md is out of date: run `make docs`\n{diff[:3000]}"


def test_docs_cover_every_builtin_type_with_units():
    from nodes.registry import builtin_schemas
    text = DOC.read_text(encoding="utf-8")
    for s in builtin_schemas():
        assert f"(`{s.type_id}`, v{s.version})" in text
        for p in s.params:
            assert f"| `{p.name}` |" in text
    assert "| `shadow_gain` | float | `1.0` | [0.0, 4.0] | × |" in text


def test_markdown_shows_a_plugin_param_unit_and_escapes_pipes():
    from app.cli_nodes import markdown
    from nodes.schema import NodeSchema, Param, Port
    from nodes.types import PortType
    s = NodeSchema(type_id="doc_test", title="Doc test", category="Test", description="a | b",
                   execute=lambda ctx, i, p: {}, outputs=(Port("image", PortType.IMAGE, "x"),),
                   params=(Param("stops", float, default=0.0, min=-10.0, max=10.0, unit="EV", description="c|d"),))
    md = markdown([s])
    assert "a \\| b" in md and "| `stops` | float | `0.0` | [-10.0, 10.0] | EV | c\\|d |" in md
