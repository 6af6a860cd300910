"""Half-float layers by default (issue 17): ``precision`` auto / half / float /
half_basis of :func:`renderer.layer_stack.write_layer_stack`, the Export Layer
Stack node (version 2, and its migration from version 1's ``half``), ``--set
export.half=...`` and ``neucomp run --float-layers``.  What is stored is read
by a second reader, OpenEXR's per-channel API (the channel's numpy dtype comes
from the file's pixel type), and by Debian's ``exrheader`` where installed."""
import copy
import json
import re
import shutil
import subprocess

import numpy as np
import OpenEXR
import pytest

from app.cli import main
from nodes.batch import apply_assignments, replay
from nodes.errors import GraphError
from nodes.graph_file import graph_from_dict, graph_to_dict, load_graph
from renderer.errors import InputError
from renderer.image_io import write_image
from renderer.layer_stack import HALF_MAX, read_layer_stack, write_layer_stack
from test_bad_input import PASS_THROUGH as _PHOTO_BLEND_VIEWER

H, W = 12, 16
#: Half's unit roundoff (11 significant bits) and half the spacing of its subnormals.
U_HALF, SUBNORMAL_HALF = 2.0 ** -11, 2.0 ** -25


def stored(path):
    """EXR channel name -> numpy dtype of its pixels, as OpenEXR reads the file."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: ch.pixels.dtype for name, ch in f.channels().items()}


def layer_types(path):
    """Layer -> the set of its channels' dtypes (unprefixed channels under '')."""
    out = {}
    for name, dtype in stored(path).items():
        out.setdefault(name.rpartition(".")[0], set()).add(dtype)
    return out


def mixed_layers(rng):
    return {
        "B": rng.uniform(0, 4, (H, W, 3)).astype(np.float32),              # a photo: fits
        "C_sh0": rng.normal(0, 1, (H, W, 3)).astype(np.float32),           # signed per-basis slice: fits
        "S": rng.uniform(0, 1, (H, W, 1)).astype(np.float32),
        "sun": np.full((H, W, 3), 2.0e5, np.float32),                      # over 65504: float
        "id": rng.integers(0, 4, (H, W, 1)).astype(np.float32),            # object indices: always float
        "count": np.full((H, W, 1), 4097.0, np.float32),                   # whole numbers over 2048: float
    }


def test_auto_stores_half_where_the_values_fit(tmp_path):
    layers = mixed_layers(np.random.default_rng(1))
    path = tmp_path / "auto.exr"
    write_layer_stack(path, layers, {"seed": 1}, precision="auto", default_layer="B")
    types = layer_types(path)
    assert types["B"] == types["C_sh0"] == types["S"] == types[""] == {np.dtype(np.float16)}
    assert types["sun"] == types["id"] == types["count"] == {np.dtype(np.float32)}
    stack = read_layer_stack(path)
    assert stack.metadata == {"seed": 1, "precision": "auto"}
    with OpenEXR.File(str(path)) as f:
        assert f.header()["neucomp_precision"] == "auto"
    for name in ("sun", "id", "count"):
        np.testing.assert_array_equal(stack.layers[name], layers[name])


def test_half_rounding_is_within_eleven_significant_bits(tmp_path):
    rng = np.random.default_rng(2)
    # values over many octaves, both signs, down into half's subnormals and up to its largest number
    v = (rng.choice([-1.0, 1.0], (H, W, 3)) * 10.0 ** rng.uniform(-9, np.log10(HALF_MAX), (H, W, 3)))
    v = v.astype(np.float32)
    v[0, 0, 0] = HALF_MAX
    path = tmp_path / "r.exr"
    write_layer_stack(path, {"X": v}, precision="auto")
    assert layer_types(path)["X"] == {np.dtype(np.float16)}
    back = read_layer_stack(path).layers["X"]
    err = np.abs(back.astype(np.float64) - v)
    assert np.all(err <= np.maximum(U_HALF * np.abs(v), SUBNORMAL_HALF))
    assert err.max() > 0           # it was rounded: the bound is not met by storing float


def test_float_half_and_half_basis(tmp_path):
    layers = mixed_layers(np.random.default_rng(3))
    del layers["sun"]
    write_layer_stack(tmp_path / "f.exr", layers, precision="float")
    assert set().union(*layer_types(tmp_path / "f.exr").values()) == {np.dtype(np.float32)}
    write_layer_stack(tmp_path / "h.exr", layers, precision="half")
    types = layer_types(tmp_path / "h.exr")
    assert types.pop("id") == {np.dtype(np.float32)}          # exact indices in every precision
    assert set().union(*types.values()) == {np.dtype(np.float16)}
    # half_basis is version 1's half=True: the per-basis slices half, the rest float
    write_layer_stack(tmp_path / "hb.exr", layers, precision="half_basis")
    write_layer_stack(tmp_path / "old.exr", layers, half=True)
    assert layer_types(tmp_path / "hb.exr") == layer_types(tmp_path / "old.exr")
    assert layer_types(tmp_path / "hb.exr")["C_sh0"] == {np.dtype(np.float16)}
    assert layer_types(tmp_path / "hb.exr")["B"] == {np.dtype(np.float32)}
    assert "precision" not in read_layer_stack(tmp_path / "old.exr").metadata    # only when asked for


@pytest.mark.parametrize("kwargs, fragment", [
    ({"precision": "half"}, "'sun' has values up to 200000"),
    ({"precision": "double"}, "unknown precision 'double'"),
    ({"precision": "auto", "half": True}, "either half or precision"),
    ({"precision": "auto", "half": ["B"]}, "either half or precision"),
])
def test_precision_errors_name_the_file(tmp_path, kwargs, fragment):
    with pytest.raises(InputError, match=re.escape(fragment)) as info:
        write_layer_stack(tmp_path / "bad.exr", mixed_layers(np.random.default_rng(4)), **kwargs)
    assert "bad.exr" in str(info.value)
    assert not (tmp_path / "bad.exr").exists()
    with pytest.raises(InputError, match="metadata key 'precision'"):
        write_layer_stack(tmp_path / "bad.exr", {"B": np.zeros((2, 2, 3))}, {"precision": 1}, precision="auto")


def test_auto_shrinks_a_stack(tmp_path):
    # smooth layers as a render gives them (noise would not compress either way)
    y, x = np.mgrid[0:96, 0:128].astype(np.float32) / 96.0
    layers = {f"C_sh{i}": np.stack([np.sin(x * (i + 1)) * y, np.cos(y * (i + 2)) * x, x * y * i], -1)
              for i in range(9)}
    layers["B"] = np.stack([x, y, x * y], -1) * 3.0
    write_layer_stack(tmp_path / "f.exr", layers, precision="float")
    write_layer_stack(tmp_path / "a.exr", layers, precision="auto")
    size_f, size_a = (tmp_path / "f.exr").stat().st_size, (tmp_path / "a.exr").stat().st_size
    assert size_a < 0.6 * size_f, (size_a, size_f)


@pytest.mark.skipif(shutil.which("exrheader") is None, reason="exrheader is not installed")
def test_exrheader_lists_the_pixel_types(tmp_path):
    path = tmp_path / "auto.exr"
    write_layer_stack(path, mixed_layers(np.random.default_rng(5)), precision="auto")
    text = subprocess.run(["exrheader", str(path)], check=True, capture_output=True, text=True).stdout
    bits = {m.group(1): int(m.group(2))
            for m in re.finditer(r"^ {4}(\S+), (16|32)-bit floating-point", text, re.M)}
    assert bits["B.R"] == bits["C_sh0.G"] == bits["S.Y"] == 16
    assert bits["sun.R"] == bits["id.Y"] == bits["count.Y"] == 32
    assert 'neucomp_precision (type string): "auto"' in text


# --------------------------------------------------------------------------- the node and its migration

def _doc(version, params):
    return {"schema": 1, "nodes": {"export": {"type": "export_stack", "version": version, "params": params}}}


@pytest.mark.parametrize("params, precision", [({"path": "x.exr", "half": False}, "float"),
                                               ({"path": "x.exr", "half": True}, "half_basis"),
                                               ({"path": "x.exr"}, "float")])
def test_version_1_half_keeps_its_meaning(params, precision):
    graph = graph_from_dict(_doc(1, params))
    node = graph.nodes["export"]
    assert node.version == 3 and node.params["precision"] == precision and "half" not in node.params
    assert node.params["layer_names"] == "letters"        # version 1 wrote the paper's letters
    again = graph_from_dict(graph_to_dict(graph))
    assert again.nodes["export"].params["precision"] == precision


def test_a_new_node_is_auto_and_bad_values_are_refused():
    assert graph_from_dict(_doc(2, {})).nodes["export"].params["precision"] == "auto"
    with pytest.raises(GraphError, match="'half' must be true or false"):
        graph_from_dict(_doc(1, {"half": "yes"}))
    with pytest.raises(GraphError, match="precision"):
        graph_from_dict(_doc(2, {"precision": "double"}))
    with pytest.raises(GraphError, match="no parameter 'half'"):
        graph_from_dict(_doc(2, {"half": True}))     # version 2 has no half


def test_set_half_still_works_with_a_note(capsys):
    graph = graph_from_dict(_doc(2, {}))
    apply_assignments(graph, ["export.half=true"])
    assert graph.nodes["export"].params["precision"] == "half_basis"
    assert "'half' is retired" in capsys.readouterr().err
    apply_assignments(graph, ["export.half=false", "export.precision=half"])
    assert graph.nodes["export"].params["precision"] == "half"
    with pytest.raises(GraphError, match="half"):
        apply_assignments(graph, ["export.half=2"])


#: test_bad_input's photo → blend → viewer graph with an Export Layer Stack (version 2) of the
#: composite and the photo
PASS_THROUGH = copy.deepcopy(_PHOTO_BLEND_VIEWER)
PASS_THROUGH["nodes"]["export"] = {"type": "export_stack", "version": 2,
                                   "inputs": {"composite": ["blend", "composite"], "background": ["photo", "image"]}}


def test_neucomp_run_float_layers(tmp_path, capsys):
    graph = tmp_path / "g.json"
    graph.write_text(json.dumps(PASS_THROUGH))
    write_image(tmp_path / "p.png", np.random.default_rng(6).random((8, 10, 3), dtype=np.float32))
    for flags, dtype in (([], np.float16), (["--float-layers"], np.float32)):
        out = tmp_path / f"out{len(flags)}"
        assert main(["run", str(graph), "-i", str(tmp_path / "p.png"), "-o", str(out), "-q", "--layers",
                     *flags]) == 0
        assert set(stored(out / "p.exr").values()) == {np.dtype(dtype)}
        assert read_layer_stack(out / "p.exr").metadata["precision"] == ("float" if flags else "auto")
    # replay sets the exporters' precision for the run only
    loaded = load_graph(str(graph))
    replay(loaded, [tmp_path / "p.png"], tmp_path / "again", layers=True, layer_precision="float")
    assert set(stored(tmp_path / "again" / "p.exr").values()) == {np.dtype(np.float32)}
    assert loaded.nodes["export"].params["precision"] == "auto"
    assert main(["run", str(graph), "-i", str(tmp_path / "p.png"), "-o", str(tmp_path / "x"),
                 "--float-layers"]) == 2
    assert "--float-layers" in capsys.readouterr().err


def test_the_default_stack_of_batch_replay_is_auto(tmp_path):
    doc = json.loads(json.dumps(PASS_THROUGH))
    del doc["nodes"]["export"]
    (tmp_path / "g.json").write_text(json.dumps(doc))
    write_image(tmp_path / "p.png", np.random.default_rng(7).random((8, 10, 3), dtype=np.float32))
    for flags, dtype in (([], np.float16), (["--float-layers"], np.float32)):
        out = tmp_path / f"out{len(flags)}"
        assert main(["run", str(tmp_path / "g.json"), "-i", str(tmp_path / "p.png"), "-o", str(out), "-q",
                     "--layers", *flags]) == 0
        assert set(stored(out / "p.exr").values()) == {np.dtype(dtype)}


def test_the_apps_export_without_an_export_node_stores_half_where_values_fit(tmp_path):
    # File > Export Layer Stack on a graph with no Export Layer Stack node writes every image
    # output as <node>_<port>, with the node's default precision (auto)
    from app.window_exports import ExportActions
    from nodes.graph import Graph
    rng = np.random.default_rng(5)
    photo = rng.uniform(0, 4, (H, W, 3)).astype(np.float32)
    big = np.full((H, W, 1), 1e6, np.float32)                    # over the half range: stays float
    path = tmp_path / "app.exr"
    ExportActions._write_stack(str(path), {("photo", "image"): photo, ("sum", "value"): big},
                               ("photo", "image"), Graph(str(tmp_path)))
    types = layer_types(path)
    assert types["photo_image"] == {np.dtype(np.float16)} and types["composite"] == {np.dtype(np.float16)}
    assert types["sum_value"] == {np.dtype(np.float32)}
    back = read_layer_stack(path)
    assert np.allclose(back.layers["photo_image"], photo, rtol=U_HALF, atol=SUBNORMAL_HALF)
