"""Running the shadow and reflection networks on a box of their grid (nets.region_run): the cut
models give the whole models' output, the box is where the support is, aligned to the U-Net's
cells, and a model with a frame-wide operation other than a mean is not cut."""
from __future__ import annotations

import numpy as np
import pytest

from nets.region_run import MARGIN_CELLS, split_model, support_box
from resources import RESOURCES_DIR

MODELS = RESOURCES_DIR / "models"


def _session(data: bytes):
    import onnxruntime as ort
    return ort.InferenceSession(data, providers=["CPUExecutionProvider"])


def _inputs(kind: str, h: int, w: int, rng) -> dict[str, np.ndarray]:
    def smooth(c):      # photo-like: a gradient and noise, positive
        y = np.linspace(0.2, 0.8, h, dtype=np.float32)[None, None, :, None]
        return (y + 0.1 * rng.random((1, c, h, w), np.float32)).astype(np.float32)
    if kind == "shadow":
        si = np.zeros((1, 9, h, w), np.float32)
        si[:, :, 40:70, 60:110] = 0.05 * rng.random((1, 9, 30, 50), np.float32)
        return {"B": smooth(3), "shadow_inputs": si}
    refl = np.zeros((1, 3, h, w), np.float32)
    refl[:, :, 50:80, 90:130] = rng.random((1, 3, 30, 40), np.float32) - 0.3
    return {"F": smooth(8), "refl_glossy": refl, "refl_spec": 0.5 * refl}


@pytest.mark.parametrize("kind, multiple, statistic_inputs",
                         [("shadow", 16, ("B",)), ("reflection", 8, ("refl_glossy", "refl_spec"))])
def test_the_cut_model_on_the_whole_frame_is_the_model(kind, multiple, statistic_inputs):
    data = (MODELS / f"{kind}.onnx").read_bytes()
    split = split_model(data)
    assert split is not None
    assert split.multiple == multiple and split.margin == MARGIN_CELLS * multiple
    assert split.statistic_inputs == statistic_inputs and len(split.statistic_names) == 1
    feeds = _inputs(kind, 128, 228, np.random.default_rng(1))
    whole = _session(data).run(None, feeds)[0]
    stats = _session(split.statistics).run(None, {k: feeds[k] for k in statistic_inputs})
    assert stats[0].shape == (1, 1, 1, 1)
    boxed = _session(split.box).run(None, {**feeds, **dict(zip(split.statistic_names, stats))})[0]
    assert np.allclose(boxed, whole, rtol=1e-5, atol=1e-6 * float(np.abs(whole).max()))


@pytest.mark.parametrize("kind", ["shadow", "reflection"])
def test_a_box_around_the_support_gives_the_whole_frames_output_there(kind):
    from nets.inference import load_model
    model = load_model(MODELS / f"{kind}.onnx", kind)
    feeds = _inputs(kind, 128, 228, np.random.default_rng(2))
    name = model.spec.outputs[0].name
    whole = model.run(1, **feeds)[name][0]
    live = feeds["shadow_inputs" if kind == "shadow" else "refl_glossy"][0].any(axis=0)
    box = support_box(live[..., None].astype(np.float32), model.region_model().margin, model.region_model().multiple)
    x0, y0, x1, y1 = box
    assert (x1 - x0) * (y1 - y0) < 0.6 * 128 * 228, "the box is most of the frame: the test shows nothing"
    crop = model.run_in_box(box, 1, **feeds)[name][0]
    assert crop.shape[1:] == (y1 - y0, x1 - x0)
    inside = whole[:, y0:y1, x0:x1][:, live[y0:y1, x0:x1]]
    got = crop[:, live[y0:y1, x0:x1]]
    # what the network changes (the shadow's output less the raw shadow), kept to a percent
    base = feeds["shadow_inputs"][0].sum(axis=0)[y0:y1, x0:x1][live[y0:y1, x0:x1]] if kind == "shadow" else 0.0
    assert np.abs(got - inside).max() <= 0.01 * float(np.abs(inside - base).max())


def test_the_support_box_is_aligned_grown_and_clipped():
    w = np.zeros((128, 228, 1), np.float32)
    assert support_box(w, 32, 16) is None
    w[50:60, 100:103] = 0.5
    x0, y0, x1, y1 = support_box(w, 32, 16)
    assert (x0, y0) == (64, 16) and (x1, y1) == (144, 96)
    assert x0 % 16 == 0 and y0 % 16 == 0 and x1 % 16 == 0 and y1 % 16 == 0
    w[:] = 0
    w[120:128, 220:228] = 1.0          # at the corner: clipped to the grid, not to a multiple
    assert support_box(w, 32, 16) == (176, 80, 228, 128)


def _tiny_model(op: str) -> bytes:
    """A 1-channel model: x / <frame statistic> (op ReduceMean or ReduceMax), or a global pool."""
    import onnx
    from onnx import TensorProto, helper
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["batch", 1, "h", "w"])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["batch", 1, "h", "w"])
    if op == "GlobalAveragePool":
        stat = helper.make_node(op, ["x"], ["s"])
    else:
        stat = helper.make_node(op, ["x"], ["s"], axes=[1, 2, 3], keepdims=1)
    div = helper.make_node("Div", ["x", "s"], ["y"])
    graph = helper.make_graph([stat, div], "tiny", [x], [y])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]).SerializeToString()


def test_only_frame_wide_means_are_cut():
    split = split_model(_tiny_model("ReduceMean"))
    assert split is not None and split.multiple == 1
    x = np.random.default_rng(0).random((1, 1, 6, 7), np.float32) + 0.5
    stats = _session(split.statistics).run(None, {"x": x})
    y = _session(split.box).run(None, {"x": x[:, :, 1:4, 2:6], split.statistic_names[0]: stats[0]})[0]
    assert np.allclose(y, x[:, :, 1:4, 2:6] / x.mean())
    assert split_model(_tiny_model("ReduceMax")) is None
    assert split_model(_tiny_model("GlobalAveragePool")) is None


def test_the_cut_is_cached_and_a_damaged_cache_is_cut_again(tmp_path, monkeypatch):
    from nets import region_run
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path))
    data = (MODELS / "reflection.onnx").read_bytes()
    first = region_run.cached_split(data)
    files = sorted(p.name for p in (tmp_path / "region-models").iterdir())
    assert len(files) == 3 and any(f.endswith(".box.onnx") for f in files)
    calls = []
    monkeypatch.setattr(region_run, "split_model", lambda d: calls.append(1) or first)
    assert region_run.cached_split(data) == first and not calls          # read back, not cut again
    box = next((tmp_path / "region-models").glob("*.box.onnx"))
    box.write_bytes(box.read_bytes()[:100])                              # damaged
    assert region_run.cached_split(data) == first and calls == [1]       # cut again
    assert box.read_bytes() == first.box                                 # and the cache mended
    unwritable = tmp_path / "file"
    unwritable.write_text("")
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(unwritable))             # a folder that cannot be made
    assert region_run.cached_split(data) == first
