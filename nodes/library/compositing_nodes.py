"""Compositing nodes: the Eq. 1 blend, constants and layer extraction."""
from __future__ import annotations

import numpy as np

from renderer.errors import InputError

from ..errors import PortValueError
from ..evaluate import INPUT_CHECKS
from ..registry import node, register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

_ZERO3 = np.zeros((1, 1, 3), np.float32)
_ZERO1 = np.zeros((1, 1, 1), np.float32)


def _blend_needs(connected: set[str]) -> dict[str, str]:
    """C∘A: the object's colour and alpha come as a pair; with one of them
    unconnected the other draws black (A without C) or nothing (C without A)."""
    if "alpha" in connected and "colour" not in connected:
        return {"colour": "is not connected while 'alpha' is: the object is drawn black (C = 0)"}
    if "colour" in connected and "alpha" not in connected:
        return {"alpha": "is not connected while 'colour' is: the object's colour is not drawn (A = 0)"}
    return {}


INPUT_CHECKS["blend"] = _blend_needs


# The house style: the declaration (ports, parameters with keyword ranges and
# units) sits beside the execute function it describes (nodes.registry.node).
@node("blend", title="Blend (Eq. 1)", category="Compositing",
      description="I = B∘(1−S)∘(1−A) + C∘A + R: the fixed composite of the paper.",
      inputs=(Port("background", PortType.IMAGE, "B, the photo"),
              Port("shadow", PortType.MASK, "S (0 when unconnected)", optional=True),
              Port("alpha", PortType.MASK, "A (0 when unconnected; needed with C)", optional=True),
              Port("colour", PortType.IMAGE, "C (0 when unconnected; needed with A)", optional=True),
              Port("reflection", PortType.IMAGE, "R (0 when unconnected)", optional=True)),
      outputs=(Port("composite", PortType.IMAGE, "I"),),
      params=(Param("shadow_gain", float, default=1.0, min=0.0, max=4.0, unit="×",
                    description="multiplies S (an artist's density control; 1 = Eq. 1)"),
              Param("reflection_gain", float, default=1.0, min=0.0, max=4.0, unit="×",
                    description="multiplies R (1 = Eq. 1)")),
      bypass={"composite": "background"})
def _blend(ctx, inputs, params):
    from renderer.fast_blend import blend_frame
    from renderer.layer_support import known_support, mark_support
    b = inputs["background"]
    layers = {"shadow": inputs.get("shadow"), "alpha": inputs.get("alpha"),
              "colour": inputs.get("colour"), "reflection": inputs.get("reflection")}
    for port, layer in layers.items():
        if layer is not None and layer.shape[:2] not in ((1, 1), b.shape[:2]):
            raise PortValueError(port, f"is {layer.shape[1]}×{layer.shape[0]} but the background is "
                                       f"{b.shape[1]}×{b.shape[0]}: resample it first")
    s = layers["shadow"] if layers["shadow"] is not None else _ZERO1
    a = layers["alpha"] if layers["alpha"] is not None else _ZERO1
    c = layers["colour"] if layers["colour"] is not None else _ZERO3
    r = layers["reflection"] if layers["reflection"] is not None else _ZERO3
    if params["shadow_gain"] != 1.0:       # a gain keeps zeros zero: the layer's support stays
        s = mark_support(s * np.float32(params["shadow_gain"]), known_support(s))
    if params["reflection_gain"] != 1.0:
        r = mark_support(r * np.float32(params["reflection_gain"]), known_support(r))
    return {"composite": blend_frame(b, s, a, c, r, threads=ctx.threads or 1)}


@node("constant", title="Constant", category="Compositing",
      outputs=(Port("image", PortType.IMAGE, "RGB from the first 3 values (or 1 value repeated)"),
               Port("mask", PortType.MASK, "the first value"),
               Port("sh", PortType.SH, "the 9 values as SH lighting (only with 9 values)")),
      params=(Param("value", "floats", default=[0.5], description="1, 3 or 9 numbers"),
              Param("width", int, default=1280, min=1, max=16384, unit="px", description="width in pixels"),
              Param("height", int, default=720, min=1, max=16384, unit="px", description="height in pixels")))
def _constant(ctx, inputs, params):
    """A constant image and mask of a given size (and SH lighting when 9 values are given)."""
    v = params["value"]
    if len(v) not in (1, 3, 9):
        raise InputError(f"parameter 'value' has {len(v)} numbers; give 1, 3 or 9")
    w, h = params["width"], params["height"]
    rgb = np.broadcast_to(np.asarray((v + v + v)[:3] if len(v) == 1 else v[:3], np.float32), (h, w, 3))
    out = {"image": np.ascontiguousarray(rgb), "mask": np.full((h, w, 1), v[0], np.float32)}
    if len(v) == 9:
        out["sh"] = np.asarray(v, np.float64)
    return out


def _extract_layer(ctx, inputs, params):
    stack, name = inputs["stack"], params["layer"]
    if name not in stack:
        raise PortValueError("stack", f"has no layer '{name}' (layers: {', '.join(sorted(stack)) or 'none'})")
    a = stack[name]
    rgb = np.repeat(a[..., :1], 3, axis=2) if a.shape[2] < 3 else a[..., :3]
    return {"image": np.ascontiguousarray(rgb, np.float32), "mask": np.ascontiguousarray(a[..., :1], np.float32)}


register(NodeSchema(
    type_id="extract_layer", title="Extract Layer", category="Compositing",
    description="One named layer of a stack, as an image (RGB) and a mask (first channel).",
    execute=_extract_layer,
    inputs=(Port("stack", PortType.STACK, "layer stack"),),
    outputs=(Port("image", PortType.IMAGE, "the layer's RGB (1-channel layers repeated)"),
             Port("mask", PortType.MASK, "the layer's first channel")),
    params=(Param("layer", "str", "B", "layer name, e.g. B, S, Rspec_sh0"),),
))
