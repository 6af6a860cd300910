"""ONNX export and what uses the exported files: parity with torch, the
loader's failure messages, the network nodes inside a graph (with bypass),
the evaluation, the benchmark, the CLI, and the rule that the app's side
never imports torch."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from renderer.errors import InputError
from renderer.sh import window_lighting
from nets.export import export_net, layout_metadata
from nets.inference import load_model
from nets.layout import FEATURE_CHANNELS, NET_NAMES, NET_SPECS
from nets.model_files import read_metadata
from nets.models import build_nets
from nodes.errors import GraphError, NodeError
from nodes.evaluate import Evaluator
from nodes.graph import Graph
from nodes.registry import get_schema, register
from nodes.schema import NodeSchema, Port
from nodes.types import PortType

from test_nets_support import make_tiny_dataset

# Tiny tensors: one thread is as fast as two, and does not stall on a shared, busy CPU.
torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Seeded random-weight networks and their ONNX files."""
    folder = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    nets = build_nets().eval()
    for kind in NET_NAMES:
        export_net(nets[kind], kind, folder / NET_SPECS[kind].file_name,
                   {"neucomp_model": kind, "input_layout": layout_metadata(kind)})
    return nets, folder


def _torch_run(net, kind, feeds):
    args = [torch.from_numpy(feeds[t.name]) for t in NET_SPECS[kind].inputs]
    with torch.no_grad():
        out = net(*args)
    return out if isinstance(out, tuple) else (out,)


@pytest.mark.parametrize("h,w", [(128, 228), (128, 128)])
def test_onnxruntime_matches_torch_at_dynamic_sizes(exported, h, w):
    nets, folder = exported
    rng = np.random.default_rng(7)
    for kind in NET_NAMES:
        session = ort.InferenceSession(str(folder / f"{kind}.onnx"), providers=["CPUExecutionProvider"])
        feeds = {}
        for t in NET_SPECS[kind].inputs:
            shape = (2, t.channels, t.size or h, t.size or w)
            values = rng.uniform(0.05, 2.0, shape) if t.name == "B" else rng.normal(0, 0.2, shape)
            feeds[t.name] = values.astype(np.float32)
        got = session.run([t.name for t in NET_SPECS[kind].outputs], feeds)
        for g, ref in zip(got, _torch_run(nets[kind], kind, feeds)):
            assert g.shape == tuple(ref.shape)
            assert np.abs(g - ref.numpy()).max() <= 1e-4, kind


def test_exported_metadata_and_dynamic_axes(exported):
    _, folder = exported
    model = onnx.load(str(folder / "shadow.onnx"))
    dims = [d.dim_param or d.dim_value for d in model.graph.input[0].type.tensor_type.shape.dim]
    assert dims == ["batch", 3, "height", "width"]
    light = onnx.load(str(folder / "light.onnx"))
    light_dims = [d.dim_param or d.dim_value for d in light.graph.input[0].type.tensor_type.shape.dim]
    assert light_dims == ["batch", 3, 128, 128]
    meta = read_metadata(folder / "reflection.onnx")
    assert meta["neucomp_model"] == "reflection"
    layout = json.loads(meta["input_layout"])
    assert [i["name"] for i in layout["inputs"]] == ["F", "refl_glossy", "refl_spec"]
    assert float(meta["parity_max_abs_error"]) <= 1e-4


def test_missing_corrupt_and_wrong_models_are_named(exported, tmp_path):
    _, folder = exported
    missing = tmp_path / "nope" / "light.onnx"
    with pytest.raises(InputError) as e:
        load_model(missing, "light")
    assert str(missing) in str(e.value) and "does not exist" in str(e.value) and "neucomp export" in str(e.value)
    corrupt = tmp_path / "shadow.onnx"
    corrupt.write_bytes(b"\x08\x07garbage" * 20)
    with pytest.raises(InputError, match=r"shadow\.onnx is not a readable ONNX model"):
        load_model(corrupt, "shadow")
    # A real network file in the wrong role.
    with pytest.raises(InputError, match=r"shadow\.onnx does not have the shape of the reflection network"):
        load_model(folder / "shadow.onnx", "reflection")
    # Right names, wrong channel count.
    x = onnx.helper.make_tensor_value_info("B", onnx.TensorProto.FLOAT, ["n", 4, 128, 128])
    y = onnx.helper.make_tensor_value_info("sh", onnx.TensorProto.FLOAT, ["n", 9])
    node = onnx.helper.make_node("ReduceMean", ["B"], ["sh"], axes=[2, 3], keepdims=0)
    graph = onnx.helper.make_graph([node], "wrong", [x], [y])
    wrong = tmp_path / "light4.onnx"
    onnx.save(onnx.helper.make_model(graph, opset_imports=[onnx.helper.make_opsetid("", 13)]), str(wrong))
    with pytest.raises(InputError, match=r"light4\.onnx does not have the shape of the light network.*B \['n', 4"):
        load_model(wrong, "light")


# ------------------------------------------------------------------ nodes

PHOTO_W, PHOTO_H, NET_W, NET_H = 256, 144, 228, 128


def _inputs_node(ctx, inputs, params):
    rng = np.random.default_rng(11)
    photo = rng.uniform(0.05, 1.0, (PHOTO_H, PHOTO_W, 3)).astype(np.float32)
    photo = cv2.GaussianBlur(photo, (0, 0), 3)
    return {"photo": photo,
            "shadow_inputs": rng.uniform(0, 0.1, (NET_H, NET_W, 9)).astype(np.float32),
            "raw_shadow": rng.uniform(0, 0.5, (PHOTO_H, PHOTO_W, 1)).astype(np.float32),
            "refl_glossy": rng.normal(0, 0.1, (NET_H, NET_W, 3)).astype(np.float32),
            "refl_spec": rng.normal(0, 0.1, (NET_H, NET_W, 3)).astype(np.float32),
            "raw_reflection": rng.uniform(0, 0.2, (PHOTO_H, PHOTO_W, 3)).astype(np.float32)}


def _register_inputs_node():
    try:
        get_schema("t_net_inputs")
    except GraphError:
        register(NodeSchema("t_net_inputs", "Net inputs", "Test", "fixed layers", _inputs_node, outputs=(
            Port("photo", PortType.IMAGE, ""), Port("shadow_inputs", PortType.FEATURES, ""),
            Port("raw_shadow", PortType.MASK, ""), Port("refl_glossy", PortType.IMAGE, ""),
            Port("refl_spec", PortType.IMAGE, ""), Port("raw_reflection", PortType.IMAGE, ""))))


def _graph(folder):
    _register_inputs_node()
    g = Graph()
    g.add_node("t_net_inputs", "src")
    g.add_node("light_net", "light", {"model": str(folder / "light.onnx")})
    g.add_node("roughness_net", "roughness", {"model": str(folder / "roughness.onnx")})
    g.add_node("shadow_net", "shadow", {"model": str(folder / "shadow.onnx")})
    g.add_node("reflection_net", "reflection", {"model": str(folder / "reflection.onnx")})
    g.add_node("blend", "blend")
    g.connect("src", "photo", "light", "background")
    g.connect("src", "photo", "roughness", "background")
    for port in ("photo", "shadow_inputs", "raw_shadow"):
        g.connect("src", port, "shadow", "background" if port == "photo" else port)
    for port in ("photo", "refl_glossy", "refl_spec", "raw_reflection"):
        g.connect("src", port, "reflection", "background" if port == "photo" else port)
    g.connect("roughness", "mask", "reflection", "mask")
    g.connect("roughness", "features", "reflection", "features")
    g.connect("src", "photo", "blend", "background")
    g.connect("shadow", "shadow", "blend", "shadow")
    g.connect("reflection", "reflection", "blend", "reflection")
    return g


def _nchw(a):
    return np.ascontiguousarray(np.moveaxis(a, -1, 0)[None], dtype=np.float32)


def test_network_nodes_in_a_graph(exported):
    _, folder = exported
    g = _graph(folder)
    ev = Evaluator(g)
    src = _inputs_node(None, {}, {})
    photo = src["photo"]
    out = ev.evaluate([("light", "sh"), ("shadow", "shadow"), ("reflection", "reflection"),
                       ("roughness", "features"), ("blend", "composite")])
    s, r = out[("shadow", "shadow")], out[("reflection", "reflection")]
    assert s.shape == (PHOTO_H, PHOTO_W, 1) and r.shape == (PHOTO_H, PHOTO_W, 3)
    assert out[("roughness", "features")].shape == (NET_H, NET_W, FEATURE_CHANNELS)

    # The same with onnxruntime sessions of our own and OpenCV resampling.
    sess = {k: ort.InferenceSession(str(folder / f"{k}.onnx"), providers=["CPUExecutionProvider"]) for k in NET_NAMES}
    b_net = cv2.resize(photo, (NET_W, NET_H), interpolation=cv2.INTER_AREA)
    s_net = sess["shadow"].run(["S"], {"B": _nchw(b_net), "shadow_inputs": _nchw(src["shadow_inputs"])})[0]
    s_want = cv2.resize(s_net[0, 0], (PHOTO_W, PHOTO_H), interpolation=cv2.INTER_LINEAR)
    assert np.allclose(s[..., 0], s_want, atol=1e-5)
    m, f = sess["roughness"].run(["M", "F"], {"B": _nchw(b_net)})
    rp = sess["reflection"].run(["R_prime"], {"F": f, "refl_glossy": _nchw(src["refl_glossy"]),
                                              "refl_spec": _nchw(src["refl_spec"])})[0]
    r_want = cv2.resize(np.moveaxis((m * rp)[0], 0, -1), (PHOTO_W, PHOTO_H), interpolation=cv2.INTER_LINEAR)
    assert np.allclose(r, r_want, atol=1e-5)
    side = PHOTO_H
    left = (PHOTO_W - side) // 2
    view = cv2.resize(photo[:, left:left + side], (128, 128), interpolation=cv2.INTER_AREA)
    c = sess["light"].run(["sh"], {"B": _nchw(view)})[0][0].astype(np.float64)
    assert np.allclose(out[("light", "sh")], window_lighting(c)[0], rtol=1e-5, atol=1e-6)
    want_i = photo * (1 - s) + r
    assert np.allclose(out[("blend", "composite")], want_i, atol=1e-5)


def test_light_net_yaw_and_intensity_turn_and_scale_the_estimate(exported):
    """The rotated estimate's radiance along ω equals the plain estimate's along R_z(−yaw) ω (and scales)."""
    from renderer import sh
    _, folder = exported
    g = _graph(folder)
    ev = Evaluator(g)
    plain = ev.evaluate([("light", "sh")])[("light", "sh")]
    g.set_param("light", "yaw_deg", 90.0)
    g.set_param("light", "intensity", 0.5)
    turned = Evaluator(g).evaluate([("light", "sh")])[("light", "sh")]
    dirs = sh.fibonacci_sphere(200)
    back = np.stack([dirs[:, 1], -dirs[:, 0], dirs[:, 2]], axis=-1)     # R_z(-90°) ω
    np.testing.assert_allclose(sh.eval_radiance(turned, dirs), 0.5 * sh.eval_radiance(plain, back), atol=1e-9)


def test_bypassed_network_nodes_pass_the_raw_layers(exported):
    _, folder = exported
    g = _graph(folder)
    g.set_bypass("shadow", True)
    g.set_bypass("reflection", True)
    src = _inputs_node(None, {}, {})
    out = Evaluator(g).evaluate([("shadow", "shadow"), ("reflection", "reflection")])
    assert np.array_equal(out[("shadow", "shadow")], src["raw_shadow"])
    assert np.array_equal(out[("reflection", "reflection")], src["raw_reflection"])


def test_missing_model_fails_the_node_with_the_file_and_how_to_make_it(exported, tmp_path):
    _, folder = exported
    g = _graph(folder)
    missing = tmp_path / "models" / "shadow.onnx"
    g.set_param("shadow", "model", str(missing))
    with pytest.raises(NodeError) as e:
        Evaluator(g).value("shadow", "shadow")
    msg = str(e.value)
    assert "node 'shadow' (shadow_net)" in msg and str(missing) in msg and "neucomp train" in msg


def test_default_model_paths_point_into_resources():
    for kind in NET_NAMES:
        schema = get_schema(f"{kind}_net")
        assert schema.param("model").default == f"$RESOURCES/models/{kind}.onnx"
        assert "model" in schema.file_params


# ------------------------------------------------------------------ evaluation, CLI, bench

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    make_tiny_dataset(folder, count=6, split=(3, 1, 2))
    return folder


def test_light_errors_on_known_cases():
    from nets.evaluate import ambient_baseline, light_errors
    c = np.array([[2.0, 0.3, 1.0, -0.2, 0.1, 0.0, 0.2, 0.1, -0.1]])
    same = light_errors(c, c)
    assert all(v[0] == pytest.approx(0.0, abs=1e-12) for v in same.values())
    double = light_errors(2 * c, c)
    assert double["sphere_si_rmse"][0] == pytest.approx(0.0, abs=1e-9)  # only the scale is wrong
    assert double["sphere_rel_rmse"][0] == pytest.approx(1.0)           # E_est − E = E
    assert double["coeff_l1"][0] == pytest.approx(np.abs(c).mean())
    assert double["brightness_log_ratio"][0] == pytest.approx(np.log(2.0))
    constant = np.array([[1.5, 0, 0, 0, 0, 0, 0, 0, 0]])
    assert np.allclose(ambient_baseline(constant), constant)  # a constant lighting is its own best constant


def test_evaluation_writes_table2_figures(exported, tiny, tmp_path):
    from nets.evaluate import evaluate, write_report
    _, folder = exported
    pano = Path("/usr/share/blender/datafiles/studiolights/world/forest.exr")
    result = evaluate(tiny, folder, progress=False, panoramas=[str(pano)] if pano.exists() else [], crops=3)
    assert result["scenes"] == 2
    for row in ("all_effects", "raw_shadow", "raw_refl"):
        assert set(result[row]) == {"l1", "l2"} and result[row]["l1"] > 0
        assert result[row]["l2"] >= result[row]["l1"]  # an RMS is never below the mean absolute value
        assert set(result["true_light"][row]) == {"l1", "l2"}
    if pano.exists():
        assert result["real_photos"]["crops"] == 3
        assert set(result["real_photos"]["ambient_baseline"]) == set(result["real_photos"]["light_net"])
    js, md = write_report(result, tmp_path / "eval-test")
    assert json.loads(Path(js).read_text())["raw_refl"] == result["raw_refl"]
    assert "| L1 |" in Path(md).read_text()


@pytest.mark.slow
def test_cli_export_and_eval_with_embedding(tiny, tmp_path):
    from nets.cli import add_eval_arguments, add_export_arguments, add_train_arguments, run_eval, run_export, run_train
    import argparse
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_train_arguments(sub), add_eval_arguments(sub), add_export_arguments(sub)
    run, models = tmp_path / "run", tmp_path / "models"
    assert run_train(parser.parse_args(["train", "--data", str(tiny), "--stage", "light", "--out", str(run),
                                        "--max-steps", "1", "--quiet"])) == 0
    assert run_export(parser.parse_args(["export", str(run), "--out", str(models)])) == 0
    assert sorted(p.name for p in models.glob("*.onnx")) == ["light.onnx", "reflection.onnx", "roughness.onnx",
                                                              "shadow.onnx"]
    meta = read_metadata(models / "light.onnx")
    assert json.loads(meta["training_data"])["split"] == {"train": 3, "val": 1, "test": 2}
    assert json.loads(meta["training"])["stages_done"] == ["light"]
    assert run_eval(parser.parse_args(["eval", "--data", str(tiny), "--models", str(models), "--embed",
                                       "--quiet", "--out", str(tmp_path / "e")])) == 0
    figures = json.loads(read_metadata(models / "shadow.onnx")["evaluation"])
    saved = json.loads((tmp_path / "e.json").read_text())
    assert figures["all_effects"] == saved["all_effects"]
    load_model(models / "shadow.onnx", "shadow")  # still a valid model after the metadata update


def test_bench_nets_reports_both_figures(exported):
    from benchmarks.networks import bench_nets
    _, folder = exported
    f = bench_nets(str(folder), repeats=3)
    assert f["network_resolution"] == "228x128" and f["random_weights"] is False
    assert f["shadow_reflection_ms"] > 0 and f["light_roughness_ms"] > 0


def test_app_side_never_imports_torch():
    code = ("import sys; import nodes.library.builtin, nets.inference, nets.evaluate, benchmarks.networks, nets.cli; "
            "from nodes.registry import get_schema; get_schema('shadow_net'); "
            "assert 'torch' not in sys.modules, sorted(m for m in sys.modules if m.startswith('torch'))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_holdout_panoramas_come_from_the_manifest(tmp_path):
    from nets.evaluate import holdout_panoramas
    pano = tmp_path / "p.exr"
    pano.write_bytes(b"x")
    manifest = {"holdout_sources": [{"name": "hdri/t/p", "kind": "equirect", "path": str(pano)},
                                    {"name": "open3d/park", "kind": "cubemap", "path": str(pano)},
                                    {"name": "hdri/t/gone", "kind": "equirect", "path": str(tmp_path / "gone.exr")}]}
    assert holdout_panoramas(manifest) == [str(pano)]
    assert holdout_panoramas({}) == []


@pytest.mark.gl
def test_bench_pipeline_times_the_per_frame_path(exported):
    from benchmarks.pipeline import bench_pipeline
    _, folder = exported
    f = bench_pipeline(str(folder), frames=2, warmup=1)
    assert f["photo"] == "1280x720" and f["network_resolution"] == "228x128"
    assert f["per_frame_ms"] >= f["render_ms"] > 0 and f["nets_ms"] > 0
    assert f["cpu_ms_per_frame"] > 0 and f["minor_faults_per_frame"] >= 0
    assert 0.0 <= f["frame_buffers_reused"] <= 1.0
    # the machine's speed before and after the frames (benchmarks/machine_speed.py)
    assert f["speed_probe_ms_before"] > 0 and f["speed_probe_ms_after"] > 0
    assert f["speed_probe_ms"] == pytest.approx(0.5 * (f["speed_probe_ms_before"] + f["speed_probe_ms_after"]),
                                                abs=1e-3)
