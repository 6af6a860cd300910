"""The node API (issue 19 item 7): ``Param`` with keyword ranges and units,
``node`` declared beside ``execute``, user node types from the entry point group
``neucomp.nodes`` and the user node folders (broken ones reported and skipped),
the shipped example plugins."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nodes.errors import GraphError
from nodes.schema import NodeSchema, Param, Port
from nodes.types import PortType

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_PACKAGE = ROOT / "examples" / "plugins" / "neucomp_example_nodes"
EXAMPLE_FOLDER = ROOT / "examples" / "plugins" / "user_nodes"


# ------------------------------------------------------------------ Param


def test_keyword_param_equals_the_positional_one():
    old = Param("gain", "float", 1.0, "the factor", 0.0, 4.0)
    new = Param("gain", float, default=1.0, min=0.0, max=4.0, description="the factor")
    assert old == new and new.minimum == 0.0 and new.maximum == 4.0 and new.unit == ""
    assert Param("n", int, default=3, minimum=1) == Param("n", "int", 3, "", 1)
    assert Param("on", bool, default=True).kind == "bool"
    assert Param("name", str, default="x").kind == "str"
    assert Param("p", Path, default="").kind == "path"
    mode = Param("mode", str, choices=("a", "b"))
    assert mode.kind == "choice" and mode.default == "a"
    assert Param("v", "floats", [1.0, 2.0, 3.0], "rgb", 0.0, 1.0, length=3).length == 3


def test_unit_and_range_reach_the_descriptions():
    p = Param("gain", float, default=1.0, min=0.0, max=4.0, unit="×", description="d")
    assert p.to_dict() == {"name": "gain", "kind": "float", "default": 1.0, "description": "d",
                           "minimum": 0.0, "maximum": 4.0, "unit": "×"}
    assert p.range_text() == "[0.0, 4.0] ×"
    assert Param("w", int, default=2, min=1, unit="px").range_text() == "≥ 1 px"
    assert "unit" not in Param("x", float, default=0.0).to_dict()


def test_keyword_range_is_enforced():
    p = Param("gain", float, default=1.0, min=0.0, max=4.0)
    assert p.coerce(2, "g") == 2.0
    with pytest.raises(GraphError, match="above the maximum 4.0"):
        p.coerce(4.5, "node 'b' parameter 'gain'")
    with pytest.raises(GraphError, match="below the minimum"):
        p.coerce(-1.0, "g")


@pytest.mark.parametrize("make, message", [
    (lambda: Param("g", complex, default=1j), "unknown parameter kind"),
    (lambda: Param("g", float), "no default"),
    (lambda: Param("g", float, default=1.0, min=2.0, max=1.0), "above maximum"),
    (lambda: Param("g", "float", 1.0, "", 0.0, min=0.0), "give its bound once"),
    (lambda: Param("bad name", float, default=1.0), "identifier"),
    (lambda: Param("g", float, default=1.0, unit="a\nb"), "short string"),
])
def test_bad_params_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_registry_refuses_a_default_outside_its_range():
    from nodes.registry import register
    schema = NodeSchema(type_id="apitest_bad_default", title="t", category="Test", description="d",
                        execute=lambda ctx, i, p: {},
                        params=(Param("gain", float, default=9.0, min=0.0, max=4.0),))
    with pytest.raises(ValueError, match="apitest_bad_default.*above the maximum"):
        register(schema)
    from nodes.registry import _SCHEMAS
    assert "apitest_bad_default" not in _SCHEMAS


def test_node_decorator_declares_beside_execute():
    from nodes.evaluate import Evaluator
    from nodes.graph import Graph
    from nodes.registry import _ORIGINS, _SCHEMAS, get_schema, node
    _SCHEMAS.pop("apitest_scale", None), _ORIGINS.pop("apitest_scale", None)   # a rerun in the same process

    @node("apitest_scale", title="Scale", category="Test",
          inputs=(Port("image", PortType.IMAGE, "in"),), outputs=(Port("image", PortType.IMAGE, "out"),),
          params=(Param("k", float, default=2.0, min=0.0, max=8.0, unit="×", description="factor"),))
    def scale(ctx, inputs, params):
        """Scales an image.

        Second paragraph, not in the description."""
        return {"image": inputs["image"] * np.float32(params["k"])}

    schema = get_schema("apitest_scale")
    assert scale.schema is schema and schema.execute is scale and schema.description == "Scales an image."
    g = Graph()
    g.add_node("constant", "c", {"value": [0.25], "width": 4, "height": 2})
    g.add_node("apitest_scale", "s", {"k": 3.0})
    g.connect("c", "image", "s", "image")
    out = Evaluator(g).evaluate([("s", "image")])
    np.testing.assert_allclose(out[("s", "image")], np.full((2, 4, 3), 0.75, np.float32))


def test_blend_is_declared_in_the_house_style_with_units():
    from nodes.registry import get_schema, origin
    blend = get_schema("blend")
    assert [(p.name, p.minimum, p.maximum, p.unit) for p in blend.params] == [
        ("shadow_gain", 0.0, 4.0, "×"), ("reflection_gain", 0.0, 4.0, "×")]
    assert blend.execute.schema is blend and origin("blend") == "builtin"
    assert get_schema("constant").param("width").unit == "px"


# ------------------------------------------------------------------ plugins (fresh processes)

BROKEN = {
    "a_syntax.py": "def broken(:\n",
    "b_raises.py": "raise RuntimeError('the plugin is broken on purpose')\n",
    "c_builtin_id.py": textwrap.dedent("""
        from nodes.api import NodeSchema, Port, PortType, register
        register(NodeSchema(type_id="blend", title="Fake blend", category="Test", description="d",
                            execute=lambda ctx, i, p: {}))
    """),
    "d_half_bad.py": textwrap.dedent("""
        from nodes.api import NodeSchema, Param, register
        register(NodeSchema(type_id="halfbad_good", title="Good", category="Test", description="d",
                            execute=lambda ctx, i, p: {}))
        register(NodeSchema(type_id="halfbad_bad", title="Bad", category="Test", description="d",
                            execute=lambda ctx, i, p: {},
                            params=(Param("gain", float, default=9.0, min=0.0, max=4.0),)))
    """),
    "_private.py": "raise RuntimeError('never imported: the name starts with _')\n",
    "e_prints.py": "print('hello from a plugin')\n",
}


def _dist_info(site: Path) -> None:
    """What ``pip install`` leaves for the example package: its metadata and
    entry points (the package itself is on PYTHONPATH beside it)."""
    d = site / "neucomp_example_nodes-0.1.0.dist-info"
    d.mkdir(parents=True)
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: neucomp-example-nodes\nVersion: 0.1.0\n")
    (d / "entry_points.txt").write_text("[neucomp.nodes]\nexample = neucomp_example_nodes\n")


def _env(node_path: str, pythonpath: list[str]) -> dict:
    env = dict(os.environ)
    env["NEUCOMP_NODE_PATH"] = node_path
    env.pop("NEUCOMP_NO_PLUGINS", None)
    env["PYTHONPATH"] = os.pathsep.join([*pythonpath, str(ROOT)])
    return env


def _neucomp(args, env, **kw):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120, **kw)


@pytest.fixture
def plugin_env(tmp_path):
    folder = tmp_path / "nodes"
    folder.mkdir()
    shutil.copy(EXAMPLE_FOLDER / "example_invert.py", folder)
    for name, text in BROKEN.items():
        (folder / name).write_text(text)
    site = tmp_path / "site"
    _dist_info(site)
    return _env(str(folder), [str(site), str(EXAMPLE_PACKAGE)]), folder


def test_example_plugins_listed_and_broken_ones_reported_and_skipped(plugin_env):
    env, folder = plugin_env
    r = _neucomp(["nodes", "--json"], env)
    assert r.returncode == 0, r.stderr
    types = {t["type"]: t for t in json.loads(r.stdout)}
    assert {"example_gain", "example_tint", "example_invert"} <= set(types)
    assert types["example_gain"]["origin"] == "entry point example (neucomp_example_nodes)"
    assert types["example_invert"]["origin"] == f"file {folder / 'example_invert.py'}"
    gain = {p["name"]: p for p in types["example_gain"]["params"]}
    assert gain["gain"]["unit"] == "×" and gain["stops"]["unit"] == "EV" and gain["gain"]["maximum"] == 4.0
    # the broken ones: skipped whole (no half-registered type), the built-in blend kept
    assert "halfbad_good" not in types and "halfbad_bad" not in types
    assert types["blend"]["title"] == "Blend (Eq. 1)" and types["blend"]["origin"] == "builtin"
    for name in ("a_syntax.py", "b_raises.py", "c_builtin_id.py", "d_half_bad.py"):
        assert name in r.stderr, r.stderr
    assert "_private.py" not in r.stderr
    assert "hello from a plugin" in r.stderr          # a plugin's print goes to stderr, stdout stays JSON
    assert "built in: a plugin may not replace it" in r.stderr and "broken on purpose" in r.stderr

    text = _neucomp(["nodes"], env)
    assert text.returncode == 0
    failed = [line for line in text.stdout.splitlines() if line.startswith("FAILED plugin")]
    assert len(failed) == 4 and all(len(line) < 400 for line in failed)
    assert any("b_raises.py: RuntimeError: the plugin is broken on purpose" in line for line in failed)
    assert "param gain (float [0.0, 4.0] ×) = 1.0" in text.stdout
    assert "example_gain (v1, Examples, from entry point example (neucomp_example_nodes))" in text.stdout

    builtin = _neucomp(["nodes", "--json", "--builtin"], env)
    assert not {"example_gain", "example_invert"} & {t["type"] for t in json.loads(builtin.stdout)}


def test_plugin_nodes_evaluate_in_a_graph(plugin_env):
    env, _ = plugin_env
    script = textwrap.dedent("""
        import json, numpy as np
        from nodes.evaluate import Evaluator
        from nodes.graph import Graph
        g = Graph()
        g.add_node("constant", "c", {"value": [0.25, 0.5, 0.75], "width": 3, "height": 2})
        g.add_node("example_gain", "gain", {"gain": 2.0, "stops": 1.0})
        g.add_node("example_tint", "tint", {"colour": [1.0, 0.5, 0.0]})
        g.add_node("example_invert", "inv", {"amount": 1.0})
        g.connect("c", "image", "gain", "image")
        g.connect("gain", "image", "tint", "image")
        g.connect("c", "mask", "inv", "mask")
        out = Evaluator(g).evaluate([("tint", "image"), ("inv", "mask")])
        print(json.dumps({"tint": out[("tint", "image")][0, 0].tolist(), "inv": float(out[("inv", "mask")][1, 2, 0])}))
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    np.testing.assert_allclose(got["tint"], [1.0, 1.0, 0.0], rtol=1e-6)   # 0.25·4, 0.5·4·0.5, 0.75·4·0
    assert got["inv"] == pytest.approx(0.75)


def test_no_plugins_switch_and_missing_folder(tmp_path):
    env = _env(str(tmp_path / "missing"), [])
    r = _neucomp(["nodes", "--json"], env)
    assert r.returncode == 0 and r.stderr == "" and "example_invert" not in r.stdout
    env = _env(str(EXAMPLE_FOLDER), [])
    env["NEUCOMP_NO_PLUGINS"] = "1"
    assert "example_invert" not in _neucomp(["nodes", "--json"], env).stdout


def test_plugin_node_in_the_app_node_menu(plugin_env):
    pytest.importorskip("PySide6")
    env, _ = plugin_env
    env["QT_QPA_PLATFORM"] = "offscreen"
    script = textwrap.dedent("""
        from PySide6.QtCore import Qt
        from PySide6.QtWidgets import QApplication, QWidget
        from app.add_node_popup import AddNodePopup
        app = QApplication([])
        parent = QWidget()
        chosen = []
        popup = AddNodePopup(parent, chosen.append)
        popup.search.setText("invert example")
        items = [popup.list.item(i) for i in range(popup.list.count())]
        print([(i.data(Qt.ItemDataRole.UserRole), i.toolTip()) for i in items])
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "('example_invert', 'example_invert (plugin: file " in r.stdout


@pytest.mark.slow
def test_example_package_installs_with_pip_and_is_listed(tmp_path):
    """The shipped example is a real installable package: pip puts it and its
    entry point in a target folder, and neucomp finds it there."""
    target, source = tmp_path / "target", tmp_path / "source"
    shutil.copytree(EXAMPLE_PACKAGE, source)          # the build's leftovers stay out of the checkout
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
                          "--quiet", "--target", str(target), str(source)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stderr[-2000:]
    assert list(target.glob("neucomp_example_nodes-*.dist-info/entry_points.txt"))
    r = _neucomp(["nodes", "--json"], _env(str(tmp_path / "none"), [str(target)]))
    assert r.returncode == 0, r.stderr
    assert {"example_gain", "example_tint"} <= {t["type"] for t in json.loads(r.stdout)}


def test_a_second_thread_waits_for_the_plugins(tmp_path):
    """While the first use loads the plugins (here a slow one), another thread's
    first use waits and then sees them too, never a half-loaded registry."""
    folder = tmp_path / "nodes"
    folder.mkdir()
    (folder / "slow.py").write_text(textwrap.dedent("""
        import time
        from nodes.api import NodeSchema, register
        time.sleep(0.5)
        register(NodeSchema(type_id="slow_plugin", title="Slow", category="Test", description="d",
                            execute=lambda ctx, i, p: {}))
    """))
    script = textwrap.dedent("""
        import threading, time
        from nodes import registry
        seen = {}
        def use(name):
            seen[name] = "slow_plugin" in {s.type_id for s in registry.all_schemas()}
        first = threading.Thread(target=use, args=("first",))
        first.start()
        time.sleep(0.1)
        use("second")
        first.join()
        print(seen["first"], seen["second"])
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=_env(str(folder), []), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "True"]
