"""Hand-off to Nuke and Blender (issue 17 item 3): the exported scripts rebuild the
composite.  Neither program runs here, so each script is read back and its
operations are done on the stack's layers in numpy (``tests/nuke_numpy.py`` for
the Nuke script's nodes; the Blender script's operation list, read with
``ast``), against the composite the Blend node wrote."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from app.cli import main
from renderer.compositing import blend
from renderer.handoff import apply_ops, composite_ops, gains
from renderer.layer_stack import read_layer_stack, write_layer_stack

sys.path.insert(0, str(Path(__file__).resolve().parent))
import nuke_numpy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


#: Half's unit roundoff: a half layer holds each value within this relative error.
U_HALF = 2.0 ** -11


def half_tolerance(stack, shadow_gain, reflection_gain):
    """How far the script's result on half layers may be from the stored (half) composite,
    per pixel: each of the five layers and the composite is rounded on its own, each by
    at most ``U_HALF`` relatively; through ``I = B(1 - gS)(1 - A) + CA + R`` that is within
    ``2**-9 (|B| (1 + g_S) + |C| + g_R |R|)``, four roundoffs of each term (plus float32
    arithmetic, 1e-6)."""
    L = stack.spec_layers()
    return 4 * U_HALF * (np.abs(L["B"]) * (1 + shadow_gain) + np.abs(L["C"])
                         + reflection_gain * np.abs(L["R"])) + 1e-6


def _stack(path: Path, shadow_gain=1.3, reflection_gain=0.6, seed=0, precision=None, layer_names=None):
    rng = np.random.default_rng(seed)
    h, w = 24, 32
    layers = {"B": rng.uniform(0, 2, (h, w, 3)), "S": rng.uniform(0, 1, (h, w, 1)),
              "A": np.clip(rng.uniform(-0.5, 1.5, (h, w, 1)), 0, 1), "C": rng.uniform(0, 1, (h, w, 3)),
              "R": rng.uniform(0, 0.2, (h, w, 3))}
    layers = {k: v.astype(np.float32) for k, v in layers.items()}
    layers["composite"] = blend(layers["B"], layers["S"] * np.float32(shadow_gain), layers["A"], layers["C"],
                                layers["R"] * np.float32(reflection_gain)).astype(np.float32)
    graph = {"nodes": {"blend": {"type": "blend", "params": {"shadow_gain": shadow_gain,
                                                             "reflection_gain": reflection_gain}}}}
    write_layer_stack(path, layers, {"graph": graph}, default_layer="composite", precision=precision,
                      layer_names=layer_names)
    return read_layer_stack(path)


def _blend_stored(stack, shadow_gain, reflection_gain):
    """Neucomp's own composite (renderer.compositing.blend) of the layers as stored."""
    L = stack.spec_layers()
    return blend(L["B"], L["S"] * np.float32(shadow_gain), L["A"], L["C"], L["R"] * np.float32(reflection_gain))


@pytest.mark.parametrize("g, layer_names", [((1.0, 1.0), "descriptive"), ((1.3, 0.6), "descriptive"),
                                            ((1.3, 0.6), "letters"), ((1.3, 0.6), None)])
def test_the_scripts_rebuild_the_composite_from_half_layers(tmp_path, g, layer_names):
    """With precision auto every layer is half, rounded independently of the composite:
    the scripts' operations on the stored layers equal Neucomp's blend of the same stored
    layers within 1e-5, and the stored composite within the half rounding; under either
    layer-name scheme (None: a stack without the header key, read as letters)."""
    stack = _stack(tmp_path / "s.exr", *g, precision="auto", layer_names=layer_names)
    assert stack.layer_names == (layer_names or "letters")
    with OpenEXR.File(str(tmp_path / "s.exr"), separate_channels=True) as f:
        assert {c.pixels.dtype for c in f.channels().values()} == {np.dtype(np.float16)}
    assert main(["export-nuke", str(tmp_path / "s.exr"), "-o", str(tmp_path / "comp.nk")]) == 0
    assert main(["export-blender", str(tmp_path / "s.exr"), "-o", str(tmp_path / "comp.py")]) == 0
    ours = _blend_stored(stack, *g)
    tol = half_tolerance(stack, *g)
    shown = nuke_numpy.interpret((tmp_path / "comp.nk").read_text(), stack.layers, stack.channels)
    tree = ast.parse((tmp_path / "comp.py").read_text())
    ops = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
               and isinstance(n.targets[0], ast.Name) and n.targets[0].id == "OPS")
    for result in (shown, apply_ops([tuple(op) for op in ops], stack.layers)):
        assert np.abs(result - ours).max() < 1e-5
        assert np.all(np.abs(result - stack.layers["composite"]) <= tol)
    # the half rounding is there (the stored composite is not the blend of the stored layers) and the
    # tolerance is far below what a wrong gain costs
    assert np.abs(ours - stack.layers["composite"]).max() > 1e-5
    wrong = _blend_stored(stack, g[0] + 0.05, g[1])
    assert not np.all(np.abs(wrong - stack.layers["composite"]) <= tol)


def test_gains_come_from_the_graph_in_the_header(tmp_path):
    stack = _stack(tmp_path / "s.exr", 1.3, 0.6)
    assert gains(stack.metadata) == (1.3, 0.6)
    assert gains({}) == (1.0, 1.0)
    assert gains({"graph": json.dumps({"nodes": {"b": {"type": "blend", "params": {"shadow_gain": 2.0}}}})}) == (2.0, 1.0)


@pytest.mark.parametrize("g", [(1.0, 1.0), (1.3, 0.6)])
def test_the_nuke_script_rebuilds_the_composite(tmp_path, g, capsys):
    stack = _stack(tmp_path / "s.exr", *g)
    L = stack.spec_layers()
    out = tmp_path / "comp.nk"
    assert main(["export-nuke", str(tmp_path / "s.exr"), "-o", str(out)]) == 0
    text = out.read_text()
    classes = [c[1] for c in nuke_numpy.parse(text) if c[0] == "node"]
    assert classes.count("Shuffle") == 5 and "Merge2" in classes and classes[-1] == "Viewer"
    assert ("Grade" in classes) == (g != (1.0, 1.0))
    shown = nuke_numpy.interpret(text, stack.layers, stack.channels)
    assert np.abs(shown - stack.layers["composite"]).max() < 1e-5
    # Changing a gain in the script changes the result as the Blend node would.
    edited = text.replace("multiply 1.3", "multiply 2.0") if g[0] != 1.0 else None
    if edited:
        want = blend(L["B"], L["S"] * np.float32(2.0), L["A"], L["C"], L["R"] * np.float32(g[1]))
        assert np.abs(nuke_numpy.interpret(edited, stack.layers, stack.channels) - want).max() < 1e-5


def test_the_scripts_shuffle_the_names_the_stack_holds(tmp_path):
    """A descriptive stack is shuffled as background, shadow, matte, colour, reflection (matte's one
    channel is A, Nuke's alpha); a letters stack as B, S, A, C, R; the operation names are the
    same under both."""
    shuffled = {}
    for layer_names in ("descriptive", "letters"):
        path = tmp_path / f"{layer_names}.exr"
        stack = _stack(path, layer_names=layer_names)
        assert main(["export-nuke", str(path), "-o", str(tmp_path / f"{layer_names}.nk")]) == 0
        nodes = [c[2] for c in nuke_numpy.parse((tmp_path / f"{layer_names}.nk").read_text())
                 if c[0] == "node" and c[1] == "Shuffle"]
        shuffled[layer_names] = [n["in"] for n in nodes]
        assert all(n["in"] in stack.layers for n in nodes)
        ops = composite_ops(*gains(stack.metadata), stack.layer_names)
        assert [op[3] for op in ops if op[1] == "layer"] == shuffled[layer_names]
        assert [op[0] for op in ops] == [op[0] for op in composite_ops(*gains(stack.metadata))]
    assert shuffled == {"descriptive": ["background", "shadow", "matte", "colour", "reflection"],
                        "letters": ["B", "S", "A", "C", "R"]}
    assert stack.channels["A"] == ["A"] and _stack(tmp_path / "d.exr", layer_names="descriptive").channels[
        "matte"] == ["A"]


def test_the_nuke_reader_refuses_what_is_not_a_script():
    with pytest.raises(ValueError, match="line 1"):
        nuke_numpy.parse("print('hello')")
    with pytest.raises(ValueError, match="not closed"):
        nuke_numpy.parse("Read {\n file {x.exr}\n")
    layers = {"alpha": np.zeros((2, 2, 1), np.float32)}
    with pytest.raises(ValueError, match="built-in"):     # what a stack with a layer named alpha would do
        nuke_numpy.interpret("Read {\n inputs 0\n}\nShuffle {\n in alpha\n}\nViewer {\n inputs 1\n}\n",
                             layers, {"alpha": ["Y"]})


def test_the_blender_script_rebuilds_the_composite(tmp_path):
    stack = _stack(tmp_path / "s.exr", 0.8, 1.5)
    out = tmp_path / "comp.py"
    assert main(["export-blender", str(tmp_path / "s.exr"), "-o", str(out)]) == 0
    tree = ast.parse(out.read_text())                      # valid Python
    literals = {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body
                if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)
                and node.targets[0].id in ("STACK", "OPS")}
    assert Path(literals["STACK"]) == (tmp_path / "s.exr").resolve()
    ops = [tuple(op) for op in literals["OPS"]]
    assert ops == [tuple(op) for op in composite_ops(0.8, 1.5)]
    assert {op[1] for op in ops} <= {"layer", "gain", "invert", "multiply", "plus"}
    assert np.abs(apply_ops(ops, stack.layers) - stack.layers["composite"]).max() < 1e-5
    assert "CompositorNodeComposite" in out.read_text()


def test_a_stack_without_the_layers_is_refused_in_one_line(tmp_path, capsys):
    write_layer_stack(tmp_path / "bare.exr", {"B": np.zeros((4, 4, 3), np.float32)}, {})
    assert main(["export-nuke", str(tmp_path / "bare.exr"), "-o", str(tmp_path / "x.nk")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bare.exr" in err[0] and "'S'" in err[0]
    assert not (tmp_path / "x.nk").exists()
    write_layer_stack(tmp_path / "bare2.exr", {"B": np.zeros((4, 4, 3), np.float32)}, {}, layer_names="descriptive")
    assert main(["export-nuke", str(tmp_path / "bare2.exr"), "-o", str(tmp_path / "x.nk")]) == 2
    assert "'shadow'" in capsys.readouterr().err      # the name the stack would hold
    assert main(["export-blender", str(tmp_path / "missing.exr"), "-o", str(tmp_path / "x.py")]) == 2


@pytest.mark.slow
def test_a_stack_from_batch_replay_hands_off(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "app.cli", "run", str(ROOT / "resources/graphs/default.json"),
                           "-i", str(ROOT / "resources/demo/photo.png"), "-o", str(out), "--layers", "--quiet",
                           "--set", "blend.shadow_gain=1.4"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    stack = read_layer_stack(out / "photo.exr")
    assert stack.metadata["precision"] == "auto"      # the default graph's export: half where it fits
    assert stack.layer_names == "descriptive" and "background" in stack.layers
    assert main(["export-nuke", str(out / "photo.exr"), "-o", str(tmp_path / "comp.nk")]) == 0
    shown = nuke_numpy.interpret((tmp_path / "comp.nk").read_text(), stack.layers, stack.channels)
    assert np.abs(shown - _blend_stored(stack, 1.4, 1.0)).max() < 1e-5
    assert np.all(np.abs(shown - stack.layers["composite"]) <= half_tolerance(stack, 1.4, 1.0))
