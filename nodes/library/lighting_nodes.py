"""Lighting nodes: SH lighting (estimated from the photo, entered, or projected
from a panorama) and relight."""
from __future__ import annotations

import functools

import numpy as np

from renderer.errors import InputError

from ..fingerprint import file_fingerprint
from ..errors import PortValueError
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

#: A soft overcast sky: mean radiance 1, light from above (c[2] > 0).
DEFAULT_COEFFICIENTS = [3.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0]


@functools.lru_cache(maxsize=4)
def _prior(path: str, fingerprint):
    from nets.light_prior import load_prior
    return load_prior(path or None)


def _estimate(ctx, inputs, params) -> np.ndarray:
    from nets.light_prior import estimate_lighting
    for port in ("background", "camera"):
        if inputs.get(port) is None:
            raise PortValueError(port, "is not connected: mode 'estimate' reads the photo and its camera")
    path = ctx.resolve(params["prior"]) if params["prior"] else ""
    prior = _prior(path, file_fingerprint(path) if path else None)
    cam = inputs["camera"]
    est = estimate_lighting(prior, inputs["background"], fov_y_deg=cam.fov_y_deg, pitch_deg=cam.pitch_deg,
                            roll_deg=cam.roll_deg)
    ctx.notes.append(f"estimated from {est.seen_cells} sky-grid cells the photo shows"
                     + (f" ({100 * est.clipped_share:.0f} % clipped)" if est.clipped_share >= 0.01 else ""))
    return est.sh


def _sh_light(ctx, inputs, params):
    from renderer import sh
    if params["mode"] == "coefficients":
        c = np.asarray(params["coefficients"], dtype=np.float64)
    elif params["mode"] == "estimate":
        c = _estimate(ctx, inputs, params)
    else:
        from renderer.image_io import read_image
        if not params["panorama"]:
            raise InputError("parameter 'panorama' is empty: choose an equirectangular HDR panorama")
        pano = read_image(ctx.resolve(params["panorama"]), max_pixels=64_000_000).rgb
        if pano.shape[1] != 2 * pano.shape[0]:
            ctx.notes.append(f"panorama is {pano.shape[1]}×{pano.shape[0]}, not 2:1; taken as equirectangular anyway")
        c = sh.luminance(sh.project_equirect(pano))
    if params["yaw_deg"]:
        c = sh.rotate_about_z(c, params["yaw_deg"])
    c = c * params["intensity"]
    if params["window"]:
        c, info = sh.window_lighting(c)
        if info.strength > 0:
            ctx.notes.append(f"windowed (band factors {np.round(info.factors, 4).tolist()}) to remove negative radiance")
    return {"sh": c}


register(NodeSchema(
    type_id="sh_light", title="SH Lighting", category="Lighting",
    description="Monochrome order-3 SH lighting: estimated from the photo (its pixels completed by a prior "
                "learnt from real panoramas, nets/light_prior.py), entered as 9 coefficients, or projected "
                "from an HDR panorama.",
    execute=_sh_light,
    inputs=(Port("background", PortType.IMAGE, "the photo (mode estimate)", optional=True),
            Port("camera", PortType.CAMERA, "the photo's camera (mode estimate)", optional=True)),
    outputs=(Port("sh", PortType.SH, "9 SH coefficients, world frame (Z up)"),),
    params=(Param("mode", "choice", "coefficients", "where the lighting comes from: estimate (from the photo "
                  "and its camera), coefficients, panorama", choices=("coefficients", "panorama", "estimate")),
            Param("coefficients", "floats", DEFAULT_COEFFICIENTS, "c[0..8], i = l(l+1)+m (mode coefficients)", length=9),
            Param("panorama", "path", "", "equirectangular HDR panorama, Blender's orientation (mode panorama)"),
            Param("yaw_deg", "float", 0.0, "rotate the lighting about +Z (degrees, counter-clockwise from above)", -360.0, 360.0),
            Param("intensity", "float", 1.0, "multiplies the lighting", 0.0, 1e6),
            Param("window", "bool", True, "window the SH so the radiance is nowhere negative (SPEC §1)"),
            Param("prior", "path", "", "lighting prior file for mode estimate (empty: the shipped "
                  "resources/models/light_prior.npz)")),
    file_params=("panorama", "prior"),
))


def _relight(ctx, inputs, params):
    from renderer.compositing import relight
    from renderer.layers import basis_layer_name
    stack, c = inputs["stack"], np.asarray(inputs["sh"], dtype=np.float32)
    name = params["layer"]
    slices = []
    for i in range(9):
        key = basis_layer_name(name, i)
        if key not in stack:
            present = sorted({k.rsplit("_sh", 1)[0] for k in stack if "_sh" in k})
            raise PortValueError("stack", f"has no per-basis layer '{key}' (per-basis layers present: "
                                          f"{', '.join(present) or 'none'})")
        slices.append(stack[key])
    out = relight(np.stack(slices), c).astype(np.float32)
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return {"image": np.ascontiguousarray(out[..., :3]), "mask": np.ascontiguousarray(out[..., :1])}


register(NodeSchema(
    type_id="relight", title="Relight", category="Lighting",
    description="Σ c_i·X^i over one per-basis layer of a stack (PRT relighting, Eq. 10/12).",
    execute=_relight,
    inputs=(Port("stack", PortType.STACK, "a stack holding <layer>_sh0 … <layer>_sh8"),
            Port("sh", PortType.SH, "lighting c")),
    outputs=(Port("image", PortType.IMAGE, "relit layer (1-channel layers repeated to RGB)"),
             Port("mask", PortType.MASK, "first channel of the relit layer")),
    params=(Param("layer", "str", "C", "per-basis layer name (C, Rspec, Rglossy, SspecB, SglossyB, Sdiffn, Sdiffd)"),),
))
