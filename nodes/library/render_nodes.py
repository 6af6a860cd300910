"""Renderer nodes (issue 3): object placement, PRT render, and the
raw shadow / raw reflection that stand in for the networks (the bypass rows of
SPEC §2, paper Table 2)."""
from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from renderer.errors import InputError

from ..fingerprint import file_fingerprint
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType


# Prepared objects (mesh + PRT) by content: moving an object re-runs this node
# with new x/y, and must not reload the file or its precomputation.
_PREPARED: OrderedDict[tuple, object] = OrderedDict()
_PREPARED_LOCK = threading.Lock()
_PREPARED_MAX = 8


def prepared_object(path: str, size_mm: float, face_budget: int, albedo: list[float] | None):
    """Load an object file and its PRT precomputation, memoised by file content
    and settings (the PRT itself is also cached on disk by mesh content)."""
    from renderer.objects import load_object
    from renderer.realtime import prepare_object
    key = (path, file_fingerprint(path), size_mm, face_budget, None if albedo is None else tuple(albedo))
    with _PREPARED_LOCK:
        if key in _PREPARED:
            _PREPARED.move_to_end(key)
            return _PREPARED[key]
    mesh = load_object(path, size_mm=size_mm or None, albedo=albedo, face_budget=face_budget)
    obj = prepare_object(mesh)
    with _PREPARED_LOCK:
        _PREPARED[key] = obj
        while len(_PREPARED) > _PREPARED_MAX:
            _PREPARED.popitem(last=False)
    return obj


def _object(ctx, inputs, params):
    from renderer.placement import Placement
    if not params["path"]:
        raise InputError("parameter 'path' is empty: choose an object file (OBJ, PLY, STL, OFF, GLB)")
    albedo = params["albedo"] if params["colour"] == "constant" else None
    obj = prepared_object(ctx.resolve(params["path"]), params["size_mm"], params["face_budget"], albedo)
    for w in getattr(obj, "mesh", obj).warnings:
        ctx.notes.append(w)
    placement = Placement(params["x"], params["y"], params["yaw"], params["scale"]).validate()
    return {"object": obj, "placement": placement}


register(NodeSchema(
    type_id="object", title="Object", category="Scene",
    description="A virtual object standing on the floor: its file, position, yaw, scale and albedo.",
    execute=_object,
    outputs=(Port("object", PortType.OBJECT, "mesh with its PRT precomputation (object frame)"),
             Port("placement", PortType.PLACEMENT, "position, yaw and scale on the floor")),
    params=(Param("path", "path", "$RESOURCES/objects/teapot.ply", "OBJ, PLY, STL, OFF, glTF or GLB file"),
            Param("x", "float", 0.0, "position on the floor, +X to the right (mm)", -1e6, 1e6),
            Param("y", "float", 0.0, "position on the floor, +Y away from the camera (mm)", -1e6, 1e6),
            Param("yaw", "float", 0.0, "rotation about the vertical, anticlockwise from above (degrees)", -360.0, 360.0),
            Param("scale", "float", 1.0, "uniform scale", 0.001, 1000.0),
            Param("size_mm", "float", 0.0, "rescale so the largest extent is this size (0 keeps the file's size)",
                  0.0, 1e6),
            Param("colour", "choice", "file", "albedo from the file's colours/texture, or the constant below",
                  choices=("file", "constant")),
            Param("albedo", "floats", [0.8, 0.8, 0.8], "constant linear albedo (colour 'constant')", 0.0, 1.0, length=3),
            Param("face_budget", "int", 20000, "meshes with more faces are simplified for real time", 100, 10_000_000)),
    file_params=("path",),
))

# One layer renderer per OS thread (its OpenGL context is thread-bound).
# Keyed by threading.get_ident(), not a threading.local: in the app's QThread
# evaluation worker (a thread Python did not start, shown as "Dummy-1") a
# threading.local was observed to come back empty on every evaluation, so
# every frame built new GL buffers, compiled its shaders again and leaked the
# old ones (tests/test_app_placement.py checks one renderer serves a drag).
_RENDERERS: dict[int, object] = {}
_RENDERERS_LOCK = threading.Lock()


def layer_renderer():
    """The calling thread's :class:`renderer.realtime.LayerRenderer`, made on first use."""
    from renderer.realtime import LayerRenderer
    ident = threading.get_ident()
    with _RENDERERS_LOCK:
        r = _RENDERERS.get(ident)
    if r is None:
        r = LayerRenderer()
        with _RENDERERS_LOCK:
            _RENDERERS[ident] = r
    return r


def _prt_render(ctx, inputs, params):
    b = inputs["background"]
    h, w = b.shape[:2]
    c = np.asarray(inputs["sh"], np.float64)
    c_rgb = inputs.get("sh_rgb")
    if c_rgb is not None:
        from renderer.sh import luminance
        c_rgb = np.asarray(c_rgb, np.float64)
        gap = float(np.max(np.abs(luminance(c_rgb) - c)))
        if gap > 1e-6 * max(1.0, float(np.max(np.abs(c)))):
            ctx.notes.append(f"sh is not the luminance of sh_rgb (they differ by up to {gap:.3g}): the colour "
                             f"layer and the shadow/reflection layers are lit differently")
    layers = layer_renderer().render(inputs["object"], inputs["placement"], inputs["camera"], c, w, h,
                                     short_side=params["net_short_side"], per_basis=params["per_basis"],
                                     bounce_albedo=params["floor_albedo"], c_rgb=c_rgb)
    for name, ms in layers.timings.items():
        ctx.notes.append(f"{name} {ms:.1f} ms")
    return {
        "colour": layers.colour, "alpha": layers.alpha,
        "shadow_inputs": layers.shadow_inputs, "raw_shadow": layers.raw_shadow,
        "rspec": layers.rspec, "refl_spec": layers.refl_spec_input, "refl_glossy": layers.refl_glossy_input,
        "rendered": layers,
    }


register(NodeSchema(
    type_id="prt_render", title="PRT Render", category="Render",
    description="Colour, alpha, shadow and reflection layers of the object under the SH lighting (paper §3.3). "
                "With sh_rgb connected the colour layer is lit per channel by the RGB lighting; alpha, shadow "
                "and reflection layers (and so the networks' inputs) keep the monochrome sh.",
    execute=_prt_render,
    inputs=(Port("background", PortType.IMAGE, "the photo (gives the image size)"),
            Port("camera", PortType.CAMERA, "photo camera"),
            Port("object", PortType.OBJECT, "object with PRT data"),
            Port("placement", PortType.PLACEMENT, "object placement"),
            Port("sh", PortType.SH, "lighting c (world frame): every layer but the colour layer when sh_rgb "
                 "is connected"),
            Port("sh_rgb", PortType.SH_RGB, "RGB lighting of the colour layer C (world frame, its luminance "
                 "should be sh); unconnected: C is lit by sh", optional=True)),
    outputs=(Port("colour", PortType.IMAGE, "C at full resolution"),
             Port("alpha", PortType.MASK, "A at full resolution"),
             Port("shadow_inputs", PortType.FEATURES, "c_i·S_diff,n^i / Σ c·S_diff,d (9 ch, network resolution)"),
             Port("raw_shadow", PortType.MASK, "S_diff, Eq. 11 (network resolution)"),
             Port("rspec", PortType.IMAGE, "R_spec: mirror reflection (network resolution)"),
             Port("refl_spec", PortType.IMAGE, "R_spec − S_spec∘B (network resolution)"),
             Port("refl_glossy", PortType.IMAGE, "R_glossy − S_glossy∘B (network resolution)"),
             Port("rendered", PortType.LAYERS, "every rendered layer (to the PRT Layer Stack node for export)")),
    params=(Param("net_short_side", "int", 128, "network resolution: short side in pixels (aspect kept)", 16, 1024),
            Param("per_basis", "bool", False, "also produce every per-basis layer (for export; slower)"),
            Param("floor_albedo", "float", 0.5, "albedo of the Lambertian floor whose bounced light reaches the "
                  "object in the colour layer (0: no floor bounce; the paper's reference floor is 0.5)", 0.0, 1.0)),
    thread_bound=True,      # its OpenGL context belongs to the thread that made it
))


def _prt_layers(ctx, inputs, params):
    return {"stack": inputs["rendered"].to_layer_dict(size=params["size"])}


register(NodeSchema(
    type_id="prt_layers", title="PRT Layer Stack", category="Render",
    description="The PRT render's layers under SPEC §3 names (A, C, Rspec, ..., and <layer>_sh<i> per basis) "
                "as a layer stack, for export. Built only when something asks for it, so dragging stays fast.",
    execute=_prt_layers,
    inputs=(Port("rendered", PortType.LAYERS, "the PRT Render node's layers"),),
    outputs=(Port("stack", PortType.STACK, "the layers by name"),),
    params=(Param("size", "choice", "net", "network resolution (as the dataset) or upsampled to the photo",
                  choices=("net", "full")),),
))


def _upsampled(layer, background):
    from renderer.realtime import upsample
    h, w = background.shape[:2]
    return np.ascontiguousarray(upsample(layer, w, h), dtype=np.float32)


def _raw_shadow(ctx, inputs, params):
    return {"shadow": _upsampled(inputs["raw_shadow"], inputs["background"])}


register(NodeSchema(
    type_id="raw_shadow", title="Raw Shadow", category="Render",
    description="The raw diffuse shadow S_diff resampled to the photo: the 'raw shadow' row of paper Table 2.",
    execute=_raw_shadow,
    inputs=(Port("raw_shadow", PortType.MASK, "S_diff at network resolution"),
            Port("background", PortType.IMAGE, "the photo (gives the size)")),
    outputs=(Port("shadow", PortType.MASK, "S at full resolution"),),
))


def _raw_reflection(ctx, inputs, params):
    return {"reflection": _upsampled(inputs["rspec"], inputs["background"])}


register(NodeSchema(
    type_id="raw_reflection", title="Raw Reflection", category="Render",
    description="The specular reflection R_spec resampled to the photo: the 'raw refl.' row of paper Table 2.",
    execute=_raw_reflection,
    inputs=(Port("rspec", PortType.IMAGE, "R_spec at network resolution"),
            Port("background", PortType.IMAGE, "the photo (gives the size)")),
    outputs=(Port("reflection", PortType.IMAGE, "R at full resolution"),),
))
