"""Network nodes (issue 5): the light, roughness, shadow and reflection
networks of paper Fig. 2, run from their ONNX files with onnxruntime
(:mod:`nets.inference`; torch is never imported).

Bypassing the shadow node passes its ``raw_shadow`` input through (connect
the Raw Shadow node's photo-size output there) and bypassing the reflection
node passes ``raw_reflection`` (the Raw Reflection node's output): the "raw
shadow" and "raw refl." rows of paper Table 2 as graph variants.
"""
from __future__ import annotations

import numpy as np

from renderer.errors import InputError

from ..errors import PortValueError
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType


def _model(ctx, params, kind):
    from nets.inference import load_model
    if not params["model"]:
        raise InputError(f"parameter 'model' is empty: choose the {kind} network's ONNX file")
    return load_model(ctx.resolve(params["model"]), kind)


def _to_photo(layer, background):
    """The network-grid output at the photo's size, its support marked (a confined output's
    enlargement computes only the block around it: renderer.layer_support)."""
    from renderer.layer_support import upsample_supported
    h, w = background.shape[:2]
    return upsample_supported(layer, w, h)


def _model_param(kind):
    return Param("model", "path", f"$RESOURCES/models/{kind}.onnx", f"the {kind} network (ONNX file)")


def _light_net(ctx, inputs, params):
    from nets.inference import estimate_light
    from renderer.sh import rotate_about_z, window_lighting
    c = estimate_light(_model(ctx, params, "light"), inputs["background"], ctx.threads)
    if not np.all(np.isfinite(c)):
        raise InputError(f"the light network gave non-finite coefficients {c.tolist()}")
    if params["window"]:
        if c[0] <= 0:
            raise InputError(f"the light network estimated no positive mean radiance (c[0] = {c[0]:.4g}); "
                             f"is the photo black?")
        c, info = window_lighting(c)
        if info.strength > 0:
            ctx.notes.append(f"windowed (band factors {np.round(info.factors, 4).tolist()}) "
                             f"to remove negative radiance")
    # Rotation about Z and a positive scale keep a windowed lighting non-negative.
    if params["yaw_deg"]:
        c = rotate_about_z(c, params["yaw_deg"])
    c = c * params["intensity"]
    return {"sh": c}


register(NodeSchema(
    type_id="light_net", title="Light Network", category="Networks",
    description="Estimates the photo's monochrome SH lighting (paper Eq. 13) from its centre square at 128×128.",
    execute=_light_net,
    inputs=(Port("background", PortType.IMAGE, "the photo B, linear"),),
    outputs=(Port("sh", PortType.SH, "estimated lighting c (world frame, Z up)"),),
    params=(_model_param("light"),
            Param("yaw_deg", float, default=0.0, min=-360.0, max=360.0, unit="°",
                  description="rotate the estimate about +Z (degrees, counter-clockwise from above)"),
            Param("intensity", float, default=1.0, min=0.0, max=1e6, unit="×",
                  description="multiplies the estimate (the photo's brightness is ambiguous between light and "
                              "surfaces)"),
            Param("window", "bool", True, "window the estimate so the radiance is nowhere negative (SPEC §1)")),
    file_params=("model",),
))


def _roughness_net(ctx, inputs, params):
    from nets.inference import estimate_roughness
    m, f = estimate_roughness(_model(ctx, params, "roughness"), inputs["background"], params["net_short_side"],
                              ctx.threads)
    return {"mask": m, "features": f}


register(NodeSchema(
    type_id="roughness_net", title="Roughness Network", category="Networks",
    description="Reflection mask M and latent features F of the photo's floor (paper Eq. 15), at network resolution.",
    execute=_roughness_net,
    inputs=(Port("background", PortType.IMAGE, "the photo B, linear"),),
    outputs=(Port("mask", PortType.MASK, "M: reflection mask (network resolution)"),
             Port("features", PortType.FEATURES, "F: latent features for the reflection network (network resolution)")),
    params=(_model_param("roughness"),
            Param("net_short_side", int, default=128, min=16, max=1024, unit="px",
                  description="network resolution: short side in pixels (aspect kept)")),
    file_params=("model",),
))


def _migrate_confined(version: int, params: dict) -> dict:
    """Version 1 left the networks' output unconfined (and the reflection's
    mask from the roughness network); version 2 ran the networks on the whole
    grid: keep what such graphs rendered."""
    if version < 2:
        params.setdefault("confine", False)
    if version < 3:
        params.setdefault("extent", "frame")
    return params


def _migrate_reflection(version: int, params: dict) -> dict:
    """Version 1 also took the hidden background from the SH lighting as rendered."""
    params = _migrate_confined(version, params)
    if version < 2:
        params.setdefault("blocked", "sh")
    return params


def _confine_param():
    return Param("confine", "bool", True,
                 "keep the network's output to where the raw PRT layers say the object affects the floor "
                 "(SPEC §2, effects' support): outside it the shadow is 0 and the composite the photo")


#: The network nodes' ``extent`` choices: where a confined network runs.
EXTENTS = ("support", "frame")


def _extent_param():
    return Param("extent", "choice", "support",
                 "where a confined network runs (SPEC §2, effects' support): 'support' on the box around the "
                 "support grown by two of the U-Net's deepest cells (2-5x faster; inside the support the same "
                 "output to about 1e-5), 'frame' on the whole network grid; unconfined, always the frame",
                 choices=EXTENTS)


def _within(ctx, model, params, support):
    """The support weight to run the network within, or None for the whole grid: unconfined
    (``support`` None), ``extent`` 'frame', or a network that cannot run on a box (with a note)."""
    if support is None or params["extent"] != "support":
        return None
    if model.region_model() is None:
        ctx.notes.append("extent 'support': this network has a frame-wide operation other than a mean, "
                         "so it ran on the whole grid")
        return None
    return support


#: The network nodes' ``floor`` choices: the roughness network's estimate, or one of SPEC §3's reference floors.
FLOORS = ("estimate", "diffuse", "glossy", "mirror")


def _shadow_net(ctx, inputs, params):
    from nets.inference import refine_shadow
    if params["floor"] in ("glossy", "mirror"):
        # SPEC §3's glossy and mirror floors reflect and nothing else: no diffuse light to shadow; what
        # the object takes from them is the reflection it hides, the reflection node's −S∘B
        from renderer.layer_support import EMPTY, mark_support
        h, w = inputs["background"].shape[:2]
        return {"shadow": mark_support(np.zeros((h, w, 1), np.float32), EMPTY)}
    x = inputs["shadow_inputs"]
    if x.shape[2] != 9:
        raise PortValueError("shadow_inputs", f"has {x.shape[2]} channels; the shadow network takes the 9 "
                                              f"channels c_i·S_diff,n^i / Σ c·S_diff,d (PRT Render's shadow_inputs)")
    model = _model(ctx, params, "shadow")
    support = None
    if params["confine"]:
        from renderer.effect_support import shadow_support
        support = shadow_support(x)
    s = refine_shadow(model, inputs["background"], x, ctx.threads, _within(ctx, model, params, support))
    if support is not None:
        s = s * support
    return {"shadow": _to_photo(s, inputs["background"])}


register(NodeSchema(
    type_id="shadow_net", title="Shadow Network", category="Networks",
    description="Refines the diffuse shadow from the photo and the 9 shadow channels (paper Eq. 14), confined "
                "to where the raw shadow is; bypassed, it passes the raw shadow (paper Table 2 'raw shadow').",
    execute=_shadow_net, version=3, migrate=_migrate_confined,
    inputs=(Port("background", PortType.IMAGE, "the photo B (gives the output size)"),
            Port("shadow_inputs", PortType.FEATURES, "c_i·S_diff,n^i / Σ c·S_diff,d, 9 channels (network resolution)"),
            Port("raw_shadow", PortType.MASK, "S_diff at photo size (Raw Shadow node): passed through when bypassed",
                 optional=True, bypass_only=True)),
    outputs=(Port("shadow", PortType.MASK, "S at photo size"),),
    params=(_model_param("shadow"), _confine_param(), _extent_param(),
            Param("floor", "choice", "estimate",
                  "the floor: 'estimate' or 'diffuse' (the network's diffuse shadow), or a reference floor of "
                  "SPEC §3 the user knows that only reflects, 'glossy' or 'mirror' (S = 0: set the Reflection "
                  "Network's floor alike, whose R − S∘B then holds the darkening)", choices=FLOORS)),
    bypass={"shadow": "raw_shadow"},
    file_params=("model",),
))


#: The reflection node's ``blocked`` choices: how the background the object hides from the floor is estimated.
BLOCKED = ("sh", "clipped", "photo")


def _minus(rgb: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``rgb − x`` as a new contiguous (h, w, 3) float32, ``x`` (h, w, 1) (broadcast) or (h, w, 3)."""
    return np.ascontiguousarray(np.subtract(rgb, x), dtype=np.float32)


def _reflection_layers(inputs, params) -> tuple[np.ndarray, np.ndarray]:
    """The glossy and specular floors' ``R − S∘B`` (h, w, 3) float32 on the network grid, with the
    hidden background ``S∘B`` as ``blocked`` says (SPEC §2, effects' support)."""
    rendered = inputs.get("rendered")
    if params["blocked"] == "sh" or rendered is None:
        return inputs["refl_glossy"], inputs["refl_spec"]
    from nets.inference import resize_shared    # the photo resampled once a frame, shared with the shadow network
    zero = np.float32(0.0)
    # radiance is never negative; an irradiance-windowed SH lighting's can be (SPEC §1)
    glossy = _minus(rendered.rglossy, np.maximum(rendered.sglossyB, zero))
    if params["blocked"] == "photo":
        # on the mirror floor the photo's floor pixel is the reflected background the mirror image hides
        h, w = rendered.rspec.shape[:2]
        b = resize_shared(inputs["background"], w, h)
        spec = _minus(rendered.rspec, rendered.mirror_coverage * b)
    else:
        spec = _minus(rendered.rspec, np.maximum(rendered.sspecB, zero))
    return glossy, spec


def _reflection_net(ctx, inputs, params):
    from nets.inference import refine_reflection, resize
    glossy, spec = _reflection_layers(inputs, params)
    floor = params["floor"]
    if floor == "estimate":
        model = _model(ctx, params, "reflection")
        support = None
        if params["confine"]:
            from renderer.effect_support import reflection_support
            support = reflection_support(glossy, spec)
        r_prime = refine_reflection(model, inputs["features"], glossy, spec, ctx.threads,
                                    _within(ctx, model, params, support))
        h, w = r_prime.shape[:2]
        r = resize(inputs["mask"], w, h) * r_prime
        if support is not None:
            r = r * support
    else:
        # A known reference floor (SPEC §3): its own PRT layer, the object's
        # reflection less the background's that it hides (Eq. 12), is the
        # floor's change; the network (trained on dielectric floors, 4 %
        # reflectance) is not run.  Zero outside the layers' support.
        r_prime = np.zeros_like(glossy) if floor == "diffuse" else (glossy if floor == "glossy" else spec)
        r = r_prime
    return {"reflection": _to_photo(r, inputs["background"]), "r_prime": np.ascontiguousarray(r_prime, np.float32)}


register(NodeSchema(
    type_id="reflection_net", title="Reflection Network", category="Networks",
    description="Refines the floor reflection from the roughness features and the glossy and specular layers "
                "(paper Eq. 16), R = M∘R', confined to where the raw reflection layers are; with a known "
                "reference floor, that floor's PRT layer R_floor − S_floor∘B instead; bypassed, it passes the raw "
                "specular reflection (Table 2 'raw refl.').",
    execute=_reflection_net, version=3, migrate=_migrate_reflection,
    inputs=(Port("background", PortType.IMAGE, "the photo B (gives the output size)"),
            Port("mask", PortType.MASK, "M from the roughness network"),
            Port("features", PortType.FEATURES, "F from the roughness network"),
            Port("refl_glossy", PortType.IMAGE, "R_glossy − S_glossy∘B (network resolution)"),
            Port("refl_spec", PortType.IMAGE, "R_spec − S_spec∘B (network resolution)"),
            Port("raw_reflection", PortType.IMAGE, "R_spec at photo size (Raw Reflection node): passed through "
                                                   "when bypassed", optional=True, bypass_only=True),
            Port("rendered", PortType.LAYERS, "PRT Render's layers: the reflections and the hidden background "
                 "apart, for 'blocked' other than 'sh' (unconnected: refl_glossy and refl_spec as they come)",
                 optional=True)),
    outputs=(Port("reflection", PortType.IMAGE, "R = M∘R' at photo size"),
             Port("r_prime", PortType.IMAGE, "R' at network resolution (a reference floor: its layer; extent "
                                             "'support': 0 outside the box the network ran on)")),
    params=(_model_param("reflection"), _confine_param(), _extent_param(),
            Param("floor", "choice", "estimate",
                  "the floor: 'estimate' (the network, R = M∘R', M from the roughness network), or a reference "
                  "floor of SPEC §3 the user knows (albedo 0.5): 'diffuse' (R = 0), 'glossy' (GGX α 0.25: "
                  "R_glossy − S_glossy∘B), 'mirror' (R_spec − S_spec∘B)", choices=FLOORS),
            Param("blocked", "choice", "photo",
                  "the background the object hides from the floor, S∘B (with 'rendered' connected): 'sh' as "
                  "rendered from the SH lighting; 'clipped' that, never negative (an irradiance-windowed SH "
                  "radiance can be); 'photo' the photo itself under the mirror image (on a mirror floor the "
                  "photo's pixel is that background), clipped for the glossy floor", choices=BLOCKED)),
    bypass={"reflection": "raw_reflection"},
    file_params=("model",),
))
