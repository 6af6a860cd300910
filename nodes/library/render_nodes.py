"""Renderer nodes (issue 3): the PRT render of one object or a scene of several, and the
raw shadow / raw reflection that stand in for the networks (the bypass rows of
SPEC §2, paper Table 2)."""
from __future__ import annotations

import threading

import numpy as np

from renderer.errors import InputError

from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType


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


def _scene(ctx, inputs) -> tuple:
    """The objects to draw: the ``scene`` input, or the one ``object`` + ``placement``."""
    from renderer.multi_object import PlacedObject
    scene, obj, placement = inputs.get("scene"), inputs.get("object"), inputs.get("placement")
    if scene is not None:
        if obj is not None or placement is not None:
            raise InputError("connect either 'scene' (several objects) or 'object' and 'placement', not both")
        return tuple(scene)
    if obj is None or placement is None:
        missing = " and ".join(p for p, v in (("object", obj), ("placement", placement)) if v is None)
        raise InputError(f"input {missing} not connected: connect an object node's object and placement, "
                         f"or its scene to 'scene'")
    return (PlacedObject("object", obj, placement),)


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
    layers = layer_renderer().render_scene(_scene(ctx, inputs), inputs["camera"], c, w, h,
                                           short_side=params["net_short_side"], per_basis=params["per_basis"],
                                           bounce_albedo=params["floor_albedo"], c_rgb=c_rgb,
                                           mirror_light=params["mirror_light"], floor_bounce=params["floor_bounce"],
                                           object_masks=ctx.wants("masks"))
    ctx.notes.extend(layers.notes)
    for name, ms in layers.timings.items():
        ctx.notes.append(f"{name} {ms:.1f} ms")
    return {
        "colour": layers.colour, "alpha": layers.alpha,
        "shadow_inputs": layers.shadow_inputs, "raw_shadow": layers.raw_shadow,
        "rspec": layers.rspec, "rglossy": layers.rglossy,
        "refl_spec": layers.refl_spec_input, "refl_glossy": layers.refl_glossy_input,
        "rendered": layers, **({"masks": layers.mask_layers()} if ctx.wants("masks") else {}),
    }


def _migrate_prt_render(version: int, params: dict) -> dict:
    """Version 1 drew the mirror image with the direct light alone and lit the colour layer with the
    Lambertian floor bounce: keep what such graphs rendered."""
    if version < 2:
        params.setdefault("mirror_light", "direct")
        params.setdefault("floor_bounce", "lambertian")
    return params


register(NodeSchema(
    type_id="prt_render", title="PRT Render", category="Render",
    description="Colour, alpha, shadow and reflection layers of the object, or of every object of a scene, "
                "under the SH lighting (paper §3.3); several objects shadow, hide and reflect in each other. "
                "With sh_rgb connected the colour layer is lit per channel by the RGB lighting; alpha, shadow "
                "and reflection layers (and so the networks' inputs) keep the monochrome sh.",
    execute=_prt_render,
    inputs=(Port("background", PortType.IMAGE, "the photo (gives the image size)"),
            Port("camera", PortType.CAMERA, "photo camera"),
            Port("object", PortType.OBJECT, "object with PRT data (one object; or connect scene)",
                 optional=True),
            Port("placement", PortType.PLACEMENT, "object placement (with object)", optional=True),
            Port("scene", PortType.SCENE, "several objects: the last object node's scene (instead of "
                 "object and placement)", optional=True),
            Port("sh", PortType.SH, "lighting c (world frame): every layer but the colour layer when sh_rgb "
                 "is connected"),
            Port("sh_rgb", PortType.SH_RGB, "RGB lighting of the colour layer C (world frame, its luminance "
                 "should be sh); unconnected: C is lit by sh", optional=True)),
    outputs=(Port("colour", PortType.IMAGE, "C at full resolution"),
             Port("alpha", PortType.MASK, "A at full resolution"),
             Port("shadow_inputs", PortType.FEATURES, "c_i·S_diff,n^i / Σ c·S_diff,d (9 ch, network resolution)"),
             Port("raw_shadow", PortType.MASK, "S_diff, Eq. 11 (network resolution)"),
             Port("rspec", PortType.IMAGE, "R_spec: mirror reflection (network resolution)"),
             Port("rglossy", PortType.IMAGE, "R_glossy: glossy (GGX α 0.25) reflection (network resolution)"),
             Port("refl_spec", PortType.IMAGE, "R_spec − S_spec∘B (network resolution)"),
             Port("refl_glossy", PortType.IMAGE, "R_glossy − S_glossy∘B (network resolution)"),
             Port("rendered", PortType.LAYERS, "every rendered layer (to the PRT Layer Stack node for export)"),
             Port("masks", PortType.STACK, "full-resolution mattes: mask_<object node id> per object (they sum "
                  "to alpha) and id (1-based object index, 0 for none), to the export's masks input (made only "
                  "when something pulls it)", lazy=True)),
    params=(Param("net_short_side", "int", 128, "network resolution: short side in pixels (aspect kept)", 16, 1024),
            Param("per_basis", "bool", False, "also produce every per-basis layer (for export; slower)"),
            Param("floor_albedo", "float", 0.5, "albedo of the Lambertian floor whose bounced light reaches the "
                  "object in the colour layer (0: no floor bounce; the paper's reference floor is 0.5)", 0.0, 1.0),
            Param("mirror_light", "choice", "direct",
                  "light of the mirror image (R_spec, R_glossy and the reflection network's inputs): 'direct' "
                  "the object's direct light alone (as the dataset the reflection network learnt from); "
                  "'floor' adds the light a specular reference floor (mirror or glossy, reflectance 0.5) sends "
                  "up to the underside it shows, for a Reflection Network told that floor (docs/lighting.md: "
                  "it is then within ±25 % of path tracing on most scenes)",
                  choices=("direct", "floor")),
            Param("floor_bounce", "choice", "lambertian",
                  "the floor's light on the object in the colour layer (times floor_albedo): 'lambertian' a "
                  "diffuse floor's; 'mirror' a mirror's (the sky reflected up at the object), for a floor known "
                  "to be a mirror or glossy", choices=("lambertian", "mirror"))),
    version=2, migrate=_migrate_prt_render,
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
    """Bilinear to the photo's size; an enlargement marks its support (renderer.layer_support)."""
    from renderer.layer_support import upsample_supported
    from renderer.realtime import upsample
    h, w = background.shape[:2]
    if layer.ndim == 3 and layer.shape[0] < h and layer.shape[1] < w:
        return upsample_supported(layer, w, h)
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


#: Raw Reflection's ``floor`` choices (SPEC §3's reference floors, albedo 0.5).
RAW_FLOORS = ("mirror", "glossy", "diffuse")


def _raw_reflection(ctx, inputs, params):
    floor = params["floor"]
    if floor == "diffuse":
        # a Lambertian floor shows no reflection: R = 0 (a constant the blend broadcasts)
        return {"reflection": np.zeros((1, 1, 3), np.float32)}
    if floor == "glossy":
        if inputs.get("rglossy") is None:
            raise InputError("floor 'glossy' needs the rglossy input: connect PRT Render's rglossy")
        return {"reflection": _upsampled(inputs["rglossy"], inputs["background"])}
    return {"reflection": _upsampled(inputs["rspec"], inputs["background"])}


register(NodeSchema(
    type_id="raw_reflection", title="Raw Reflection", category="Render",
    description="The specular reflection R_spec resampled to the photo: the 'raw refl.' row of paper Table 2; "
                "for a floor the user knows, that reference floor's reflection (glossy: R_glossy; diffuse: none).",
    execute=_raw_reflection,
    inputs=(Port("rspec", PortType.IMAGE, "R_spec at network resolution"),
            Port("background", PortType.IMAGE, "the photo (gives the size)"),
            Port("rglossy", PortType.IMAGE, "R_glossy at network resolution (for floor 'glossy')", optional=True)),
    outputs=(Port("reflection", PortType.IMAGE, "R at full resolution"),),
    params=(Param("floor", "choice", "mirror", "the reference floor (SPEC §3, albedo 0.5) whose reflection is "
                  "added: 'mirror' (R_spec, paper Table 2), 'glossy' (R_glossy), 'diffuse' (none)",
                  choices=RAW_FLOORS),),
))
