"""Layer names of exported stacks (issue 17): ``descriptive`` (the default of a new
Export Layer Stack node, version 3) or the paper's ``letters`` (versions 1 and 2,
which load as letters; ``neucomp run --layer-names``).  A second reader (the
OpenEXR module itself) sees the descriptive channels; a stack without the header
key reads as letters; Load Layer Stack gives SPEC section 3 names under both."""
from __future__ import annotations

import json

import numpy as np
import OpenEXR
import pytest

from app.cli import main
from nodes.evaluate import Evaluator
from nodes.graph_file import graph_from_dict, graph_to_dict, load_graph
from renderer.errors import InputError
from renderer.image_io import write_image
from renderer.layer_stack import (DESCRIPTIVE_NAMES, RESERVED_LAYER_NAMES, file_layer_name, read_layer_stack,
                                  spec_layer_name, stack_basis, write_layer_stack)

H, W = 6, 8
#: The channels a version-2 export of the graph below wrote (the paper's letters).
LETTER_CHANNELS = ({"R", "G", "B", "composite.R", "composite.G", "composite.B", "B.R", "B.G", "B.B", "S.Y",
                    "R.R", "R.G", "R.B", "C.R", "C.G", "C.B", "A.A", "M.Y", "Rspec.R", "Rspec.G", "Rspec.B"}
                   | {f"Sdiffn_sh{i}.Y" for i in range(9)} | {f"C_sh{i}.{c}" for i in range(9) for c in "RGB"})


def _prt_like(path):
    """A letters stack as the PRT Layer Stack node gives them: per-basis slices and a combined layer."""
    rng = np.random.default_rng(4)
    layers = {f"C_sh{i}": rng.random((H, W, 3), dtype=np.float32) for i in range(9)}
    layers |= {f"Sdiffn_sh{i}": rng.random((H, W, 1), dtype=np.float32) for i in range(9)}
    layers["Rspec"] = rng.random((H, W, 3), dtype=np.float32)
    write_layer_stack(path, layers)
    return layers


def _doc(tmp_path, version=None, layer_names=None):
    """Every export port connected: constants, and PRT-like layers through Load Layer Stack."""
    _prt_like(tmp_path / "prt.exr")
    const = {"type": "constant", "params": {"value": [0.25, 0.5, 0.75], "width": W, "height": H}}
    export = {"type": "export_stack", "params": {"path": "out.exr", "precision": "float"},
              "inputs": {"composite": ["c", "image"], "background": ["c", "image"], "shadow": ["c", "mask"],
                         "reflection": ["c", "image"], "colour": ["c", "image"], "alpha": ["c", "mask"],
                         "mask": ["c", "mask"], "stack": ["prt", "stack"]}}
    if version is not None:
        export["version"] = version
    if layer_names is not None:
        export["params"]["layer_names"] = layer_names
    return {"schema": 1, "nodes": {"c": const, "prt": {"type": "load_stack", "params": {"path": "prt.exr"}},
                                   "export": export}}


def _export(tmp_path, doc=None):
    graph = graph_from_dict(doc or _doc(tmp_path), base_dir=str(tmp_path))
    Evaluator(graph).evaluate(["export"])
    with OpenEXR.File(str(tmp_path / "out.exr"), separate_channels=True) as f:
        return graph, set(f.channels()), dict(f.header())


def test_a_second_reader_sees_descriptive_names_and_no_letter_layer(tmp_path):
    graph, channels, header = _export(tmp_path)
    assert graph.nodes["export"].params["layer_names"] == "descriptive"      # a new node's default
    assert {"background.R", "shadow.Y", "reflection.G", "colour.B", "matte.A", "reflection_mask.Y",
            "reflection_specular.R", "colour_sh3.R", "shadow_numerator_sh0.Y", "composite.R"} <= channels
    layers = {c.rpartition(".")[0] for c in channels} - {""}
    assert all(len(name) > 1 and name not in RESERVED_LAYER_NAMES for name in layers), layers
    # one to one with the letters: the same channels, renamed
    assert {_to_letters(c) for c in channels} == LETTER_CHANNELS
    assert header["neucomp_layer_names"] == "descriptive"
    assert json.loads(header["neucomp_metadata"])["layer_names"] == "descriptive"
    stack = read_layer_stack(tmp_path / "out.exr")
    np.testing.assert_array_equal(stack.spec_layer("C_sh3"), stack.layers["colour_sh3"])
    np.testing.assert_array_equal(stack_basis(stack, "Sdiffn")[4], stack.layers["shadow_numerator_sh4"])
    # Load Layer Stack gives the graph's SPEC names back (what Extract Layer and Relight ask for)
    load = graph_from_dict({"schema": 1, "nodes": {"l": {"type": "load_stack", "params": {"path": "out.exr"}}}},
                           base_dir=str(tmp_path))
    loaded = Evaluator(load).value("l", "stack")
    assert set(loaded) == set(stack.spec_layers()) and {"B", "A", "M", "C_sh8", "Sdiffn_sh0"} <= set(loaded)
    assert stack.name_for("M") == "reflection_mask" and set(stack.spec_layers()) == {
        _to_letters(c).rpartition(".")[0] for c in channels} - {""}


def _to_letters(channel: str) -> str:
    layer, dot, suffix = channel.rpartition(".")
    return spec_layer_name(layer, "descriptive") + dot + suffix if dot else channel


@pytest.mark.parametrize("version", [1, 2])
def test_a_saved_graph_keeps_its_letters(tmp_path, version):
    """A version-1/2 graph file migrates to layer_names letters and writes exactly the old channel names."""
    doc = _doc(tmp_path, version=version)
    if version == 1:
        doc["nodes"]["export"]["params"] = {"path": "out.exr", "half": False}
    graph, channels, header = _export(tmp_path, doc)
    node = graph.nodes["export"]
    assert node.version == 3 and node.params["layer_names"] == "letters"
    assert channels == LETTER_CHANNELS
    assert header["neucomp_layer_names"] == "letters"
    again = graph_from_dict(graph_to_dict(graph), base_dir=str(tmp_path))     # saved as version 3: still letters
    assert again.nodes["export"].params["layer_names"] == "letters"


def test_a_stack_without_the_key_is_letters(tmp_path):
    layers = _prt_like(tmp_path / "old.exr")
    stack = read_layer_stack(tmp_path / "old.exr")
    assert "layer_names" not in stack.metadata and stack.layer_names == "letters"
    np.testing.assert_array_equal(stack.spec_layer("C_sh0"), layers["C_sh0"])
    assert stack.spec_layers().keys() == layers.keys()
    with pytest.raises(InputError, match="old.exr has no layer 'B'"):
        stack.spec_layer("B")
    write_layer_stack(tmp_path / "odd.exr", {"B": np.zeros((2, 2, 3))}, {"layer_names": "greek"})
    with pytest.raises(InputError, match=r"odd.exr: the header's layer_names is 'greek'"):
        read_layer_stack(tmp_path / "odd.exr")


def test_the_mapping_and_its_refusals(tmp_path):
    assert file_layer_name("Sdiffd_sh8", "descriptive") == "shadow_denominator_sh8"
    assert file_layer_name("mask_cup", "descriptive") == "mask_cup" and file_layer_name("B", "letters") == "B"
    for letters, name in DESCRIPTIVE_NAMES.items():
        assert spec_layer_name(name, "descriptive") == letters and name not in RESERVED_LAYER_NAMES
        assert spec_layer_name(file_layer_name(letters + "_sh4", "descriptive"), "descriptive") == letters + "_sh4"
    with pytest.raises(InputError, match="'C' and 'colour' would both be stored as 'colour'"):
        write_layer_stack(tmp_path / "x.exr", {"C": np.zeros((2, 2, 3)), "colour": np.zeros((2, 2, 3))},
                          layer_names="descriptive")
    with pytest.raises(InputError, match="unknown layer-name scheme 'greek'"):
        write_layer_stack(tmp_path / "x.exr", {"B": np.zeros((2, 2, 3))}, layer_names="greek")
    with pytest.raises(InputError, match="metadata key 'layer_names'"):
        write_layer_stack(tmp_path / "x.exr", {"B": np.zeros((2, 2, 3))}, {"layer_names": "x"},
                          layer_names="letters")


def test_neucomp_run_layer_names(tmp_path, capsys):
    """--layer-names letters gives the old names for a new graph; the node's own value comes back after."""
    doc = {"schema": 1, "nodes": {
        "photo": {"type": "load_image", "params": {"path": "x.png"}},
        "blend": {"type": "blend", "inputs": {"background": ["photo", "image"]}},
        "viewer": {"type": "viewer", "inputs": {"image": ["blend", "composite"]}},
        "export": {"type": "export_stack", "inputs": {"composite": ["blend", "composite"],
                                                      "background": ["photo", "image"]}}}}
    (tmp_path / "g.json").write_text(json.dumps(doc))
    write_image(tmp_path / "p.png", np.random.default_rng(8).random((H, W, 3), dtype=np.float32))
    for flags, layer in (([], "background"), (["--layer-names", "letters"], "B"),
                         (["--layer-names", "descriptive"], "background")):
        out = tmp_path / f"out{len(flags)}{''.join(flags)}"
        assert main(["run", str(tmp_path / "g.json"), "-i", str(tmp_path / "p.png"), "-o", str(out), "-q",
                     "--layers", *flags]) == 0
        with OpenEXR.File(str(out / "p.exr"), separate_channels=True) as f:
            assert {f"{layer}.R", f"{layer}.G", f"{layer}.B"} <= set(f.channels())
            assert f.header()["neucomp_layer_names"] == ("letters" if layer == "B" else "descriptive")
    # a shot (frame pattern) too
    for n in (1, 2):
        write_image(tmp_path / f"shot.{n:04d}.png", np.random.default_rng(n).random((H, W, 3), dtype=np.float32))
    assert main(["run", str(tmp_path / "g.json"), "-i", str(tmp_path / "shot.####.png"), "-o", str(tmp_path / "s"),
                 "-q", "--layers", "--layer-names", "letters"]) == 0
    assert read_layer_stack(tmp_path / "s" / "shot.0002.exr").channels["B"] == ["R", "G", "B"]
    assert load_graph(str(tmp_path / "g.json")).nodes["export"].params["layer_names"] == "descriptive"
    assert main(["run", str(tmp_path / "g.json"), "-i", str(tmp_path / "p.png"), "-o", str(tmp_path / "y"),
                 "--layer-names", "letters"]) == 2
    assert "--layer-names" in capsys.readouterr().err


def test_the_bundled_graphs_are_descriptive():
    from resources import RESOURCES_DIR
    for path in sorted((RESOURCES_DIR / "graphs").glob("*.json")):
        export = json.loads(path.read_text())["nodes"]["export"]
        assert export["version"] == 3 and export["params"]["layer_names"] == "descriptive", path.name
