"""Running a network on a box of its grid instead of the whole frame.

The shadow and reflection networks are U-Nets: every output pixel depends on
the inputs within its receptive field, except for one frame-wide statistic
each (the photo's mean for the shadow network, the reflection inputs' mean
square for the reflection network: ``ReduceMean`` over channels and pixels,
nets/models.py).  When their output is confined to the raw layers' support
(SPEC §2, *effects' support*), only the support's box matters, and the box is
typically a tenth to a third of the 228 × 128 grid.

:func:`split_model` cuts an ONNX model in two at those statistics:

- the *statistics* model: the frame-wide ``ReduceMean`` outputs, from the
  inputs they need (a few element-wise passes over the whole grid);
- the *box* model: the rest, with each statistic as an extra input.

Fed the whole frame's statistics, the box model run on the whole frame is the
original model (to float rounding).  Run on a box aligned to the U-Net's
deepest cell (:attr:`SplitModel.multiple` grid pixels) and grown by
:attr:`SplitModel.margin` on each side, it differs from the whole frame's
output inside the box only by what the box's zero padding reaches through
the receptive field: measured on drag frames at 1920 × 1080, a margin of two
deepest cells leaves the shadow within 3e-7 and the reflection within 1e-5 of
the whole-frame run (tests/test_region_run.py checks 1e-3 of the output's
scale).

A model with any other operation over the pixels (a global pool, a
fully-connected layer, a reduction that is not a mean) is not split
(:func:`split_model` returns None) and runs on the whole frame.

Cutting needs the ``onnx`` package, whose import takes over a second here
(its ``ml_dtypes`` extension); :func:`cached_split` keeps the two models in
Neucomp's cache folder (``region-models/``, keyed by the model file's
SHA-256), so only the first process on a machine pays for it.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

#: Operations that act on each pixel, or on a pixel's neighbourhood, or on shapes:
#: a box of the grid gives the box's share of the whole frame's result.
LOCAL_OPS = frozenset({
    "Abs", "Add", "Cast", "Clip", "Concat", "Constant", "ConstantOfShape", "Conv", "Div", "Exp",
    "Gather", "Identity", "LeakyRelu", "Log", "Mod", "Mul", "Neg", "Pad", "Relu", "Reshape",
    "Resize", "Shape", "Sigmoid", "Slice", "Sqrt", "Squeeze", "Sub", "Tanh", "Transpose", "Unsqueeze",
})
#: Reductions: local over the channel axis only; a ``ReduceMean`` over the pixels is a statistic.
REDUCTIONS = frozenset({"ReduceMean", "ReduceSum", "ReduceMax", "ReduceMin", "ReduceProd",
                        "ReduceL1", "ReduceL2", "ReduceSumSquare", "ReduceLogSumExp"})
#: Margin around the support, in units of the deepest cell (:attr:`SplitModel.multiple`).
MARGIN_CELLS = 2


@dataclass(frozen=True)
class SplitModel:
    """An ONNX model cut at its frame-wide statistics (:func:`split_model`).

    ``statistics`` and ``box`` are serialised ONNX models; ``statistic_names``
    the tensors passed from the first to the second, (N, 1, 1, 1) each;
    ``statistic_inputs`` the original inputs the statistics need;
    ``multiple`` the U-Net's deepest cell (2 ** stride-2 convolutions), px;
    ``margin`` the box's growth on each side, px.
    """

    statistics: bytes
    box: bytes
    statistic_names: tuple[str, ...]
    statistic_inputs: tuple[str, ...]
    multiple: int
    margin: int


def _axes(node, constants: dict) -> list[int] | None:
    """A reduction's axes (attribute before opset 18, second input after); None: all."""
    for a in node.attribute:
        if a.name == "axes":
            return list(a.ints)
    if len(node.input) > 1 and node.input[1]:
        values = constants.get(node.input[1])
        return None if values is None else [int(v) for v in np.ravel(values)]
    return None


def _constants(graph, names: set[str]) -> dict:
    """The values of the initializers and ``Constant`` outputs called ``names`` (the
    reductions' axes: the weights are not decoded)."""
    from onnx import numpy_helper
    out = {t.name: numpy_helper.to_array(t) for t in graph.initializer if t.name in names}
    for n in graph.node:
        if n.op_type == "Constant" and n.output[0] in names:
            for a in n.attribute:
                if a.name == "value":
                    out[n.output[0]] = numpy_helper.to_array(a.t)
    return out


def _prune(graph, outputs: list[str]) -> None:
    """Keep only the nodes, inputs and initializers that ``outputs`` need (in place)."""
    needed, keep = set(outputs), []
    for node in reversed(list(graph.node)):
        if any(o in needed for o in node.output):
            keep.append(node)
            needed.update(i for i in node.input if i)
    del graph.node[:]
    graph.node.extend(reversed(keep))
    inputs = [i for i in graph.input if i.name in needed]
    del graph.input[:]
    graph.input.extend(inputs)
    inits = [t for t in graph.initializer if t.name in needed]
    del graph.initializer[:]
    graph.initializer.extend(inits)


def split_model(data: bytes) -> SplitModel | None:
    """Cut a serialised ONNX model at its frame-wide means (see the module notes).

    Returns
    -------
    SplitModel, or None when the model has no frame-wide mean, or an
    operation whose output pixel depends on more than its neighbourhood.
    """
    import onnx
    from onnx import TensorProto, helper

    model = onnx.load_model_from_string(data)
    graph = model.graph
    constants = _constants(graph, {n.input[1] for n in graph.node if n.op_type in REDUCTIONS and len(n.input) > 1})
    statistics, strides = [], 0
    for node in graph.node:
        if node.op_type in REDUCTIONS:
            axes = _axes(node, constants)
            spatial = axes is None or any(a in (2, 3, -1, -2) for a in axes)
            if not spatial:
                continue
            keepdims = next((a.i for a in node.attribute if a.name == "keepdims"), 1)
            if node.op_type != "ReduceMean" or axes is None or sorted(a % 4 for a in axes) != [1, 2, 3] \
                    or not keepdims:
                return None
            statistics.append(node.output[0])
        elif node.op_type not in LOCAL_OPS:
            return None
        elif node.op_type == "Conv":
            s = next((list(a.ints) for a in node.attribute if a.name == "strides"), [1, 1])
            if s == [2, 2]:
                strides += 1
            elif s != [1, 1]:
                return None
    if not statistics:
        return None

    stats_model = onnx.ModelProto()
    stats_model.CopyFrom(model)
    sg = stats_model.graph
    del sg.output[:]
    sg.output.extend(helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", 1, 1, 1])
                     for name in statistics)
    _prune(sg, statistics)

    box_model = onnx.ModelProto()
    box_model.CopyFrom(model)
    bg = box_model.graph
    producers = [n for n in bg.node if n.output[0] in statistics]
    for n in producers:
        bg.node.remove(n)
    bg.input.extend(helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", 1, 1, 1])
                    for name in statistics)
    _prune(bg, [o.name for o in bg.output])
    multiple = 2 ** strides
    return SplitModel(stats_model.SerializeToString(), box_model.SerializeToString(), tuple(statistics),
                      tuple(i.name for i in sg.input), multiple, MARGIN_CELLS * multiple)


#: Version of the cut (bump when :func:`split_model` changes what it makes: older cached cuts are ignored).
CUT_VERSION = 1


def _cache_folder() -> Path:
    from datagen.lighting import cache_dir
    return cache_dir() / "region-models"


def cached_split(data: bytes) -> SplitModel | None:
    """:func:`split_model` of a serialised model, read from (or written to) the cache folder.

    A folder that cannot be written is no error: the cut is then made in
    memory each time.
    """
    key = f"{hashlib.sha256(data).hexdigest()}-v{CUT_VERSION}"
    folder = _cache_folder()
    record = folder / f"{key}.json"
    try:
        meta = json.loads(record.read_text())
        if meta.get("split") is None:
            return None
        fields = meta["split"]
        parts = {name: (folder / f"{key}.{name}.onnx").read_bytes() for name in ("statistics", "box")}
        if all(hashlib.sha256(data).hexdigest() == meta["sha256"][name] for name, data in parts.items()):
            return SplitModel(statistics=parts["statistics"], box=parts["box"],
                              statistic_names=tuple(fields["statistic_names"]),
                              statistic_inputs=tuple(fields["statistic_inputs"]),
                              multiple=int(fields["multiple"]), margin=int(fields["margin"]))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass                          # not cached, or damaged: cut again
    split = split_model(data)
    try:
        from renderer.atomic import atomic_write_bytes, atomic_write_text
        os.makedirs(folder, exist_ok=True)
        fields, digests = None, {}
        if split is not None:
            for name in ("statistics", "box"):
                data = getattr(split, name)
                atomic_write_bytes(folder / f"{key}.{name}.onnx", data)
                digests[name] = hashlib.sha256(data).hexdigest()
            fields = {k: v for k, v in asdict(split).items() if k not in ("statistics", "box")}
        # last, once the models are in place; their digests catch a damaged file
        atomic_write_text(record, json.dumps({"split": fields, "sha256": digests}))
    except OSError:
        pass
    return split


def support_box(weight: np.ndarray, margin: int, multiple: int) -> tuple[int, int, int, int] | None:
    """The box of the grid a confined network needs: where ``weight`` is non-zero, grown by
    ``margin`` px, its corner snapped down and its far side up to multiples of ``multiple``
    (so that the U-Net's stride-2 cells fall where the whole frame's do), clipped to the grid.

    Parameters
    ----------
    weight : (h, w) or (h, w, 1) float32
        A support weight (renderer.effect_support); exactly 0 outside the support.
    margin, multiple : int
        Grid pixels.

    Returns
    -------
    (x0, y0, x1, y1) int, half-open, in grid pixels; None when the weight is 0 everywhere.
    """
    import cv2
    a = np.asarray(weight).reshape(weight.shape[:2])
    x, y, bw, bh = cv2.boundingRect((a > 0).astype(np.uint8))
    if bw == 0 or bh == 0:
        return None
    h, w = a.shape
    x0, y0 = max(0, (x - margin) // multiple * multiple), max(0, (y - margin) // multiple * multiple)
    x1 = min(w, -(-(x + bw + margin) // multiple) * multiple)
    y1 = min(h, -(-(y + bh + margin) // multiple) * multiple)
    return int(x0), int(y0), int(x1), int(y1)
