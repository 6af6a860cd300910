"""Lighting nodes: SH lighting (entered or projected from a panorama) and relight."""
from __future__ import annotations

import numpy as np

from renderer.errors import InputError

from ..errors import PortValueError
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

#: A soft overcast sky: mean radiance 1, light from above (c[2] > 0).
DEFAULT_COEFFICIENTS = [3.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0]


def _sh_light(ctx, inputs, params):
    from renderer import sh
    if params["mode"] == "coefficients":
        c = np.asarray(params["coefficients"], dtype=np.float64)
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
    description="Monochrome order-3 SH lighting, entered as 9 coefficients or projected from an HDR panorama.",
    execute=_sh_light,
    outputs=(Port("sh", PortType.SH, "9 SH coefficients, world frame (Z up)"),),
    params=(Param("mode", "choice", "coefficients", "where the lighting comes from", choices=("coefficients", "panorama")),
            Param("coefficients", "floats", DEFAULT_COEFFICIENTS, "c[0..8], i = l(l+1)+m (mode coefficients)", length=9),
            Param("panorama", "path", "", "equirectangular HDR panorama, Blender's orientation (mode panorama)"),
            Param("yaw_deg", "float", 0.0, "rotate the lighting about +Z (degrees, counter-clockwise from above)", -360.0, 360.0),
            Param("intensity", "float", 1.0, "multiplies the lighting", 0.0, 1e6),
            Param("window", "bool", True, "window the SH so the radiance is nowhere negative (SPEC §1)")),
    file_params=("panorama",),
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
