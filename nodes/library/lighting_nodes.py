"""Lighting nodes: SH lighting (estimated from the photo, entered, converted
from ARCore, or projected from a panorama; monochrome and RGB) and relight."""
from __future__ import annotations

import functools

import numpy as np

from renderer.bounded_memo import BoundedMemo
from renderer.errors import InputError

from ..fingerprint import file_fingerprint
from ..errors import PortValueError
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

#: A soft overcast sky: mean radiance 1, light from above (c[2] > 0).
DEFAULT_COEFFICIENTS = [3.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0]


@functools.lru_cache(maxsize=4)
def _prior(path: str, fingerprint, aligned: bool = False):
    from nets.light_prior import ALIGNED_PRIOR_FILE, load_prior
    if not path and aligned:
        from resources import RESOURCES_DIR
        path = str(RESOURCES_DIR / "models" / ALIGNED_PRIOR_FILE)
    return load_prior(path or None)


#: The last few binned photos (by the cache keys of the photo and the camera) and panorama
#: projections (by the file), the slow part of the node.  Turning the light (``yaw_deg``,
#: ``light_azimuth_deg``: the viewer's light handle) or changing its intensity re-runs the node,
#: not the binning (tens of milliseconds a frame of the drag); the estimate from the cells takes
#: about a millisecond.
ESTIMATES = BoundedMemo(4)


#: SH Lighting's ``light_azimuth`` choices (mode estimate).
LIGHT_AZIMUTH = ("estimate", "given")


def _estimate(ctx, inputs, params) -> tuple[np.ndarray, np.ndarray]:
    from nets.light_prior import bin_photo, estimate_from_cells
    for port in ("background", "camera"):
        if inputs.get(port) is None:
            raise PortValueError(port, "is not connected: mode 'estimate' reads the photo and its camera")
    given = params["light_azimuth"] == "given"
    name = "aligned_prior" if given else "prior"
    path = ctx.resolve(params[name]) if params[name] else ""
    prior = _prior(path, file_fingerprint(path) if path else None, given)
    keys = tuple(ctx.input_keys.get(port) for port in ("background", "camera"))
    key = ("cells", keys, prior.grid.rows, prior.grid.cols) if all(keys) else None
    cells = ESTIMATES.get(key) if key is not None else None
    if cells is None:
        cam = inputs["camera"]
        cells = bin_photo(prior.grid, inputs["background"], fov_y_deg=cam.fov_y_deg, pitch_deg=cam.pitch_deg,
                          roll_deg=cam.roll_deg)
        if key is not None:
            ESTIMATES.put(key, cells)
    est = estimate_from_cells(prior, cells, float(params["light_azimuth_deg"]) if given else None)
    ctx.notes.append(f"estimated from {est.seen_cells} sky-grid cells the photo shows"
                     + (f" ({100 * est.clipped_share:.0f} % clipped)" if est.clipped_share >= 0.01 else "")
                     + (f", the light's azimuth given: {params['light_azimuth_deg']:g}°" if given else ""))
    return np.asarray(est.sh, dtype=np.float64), np.asarray(est.sh_rgb, dtype=np.float64)


def rgb_coefficients(values, mode: str) -> np.ndarray | None:
    """The ``coefficients_rgb`` parameter as RGB SH, or None when it is empty.

    Parameters
    ----------
    values : list of float
        Empty, or 27 numbers, coefficient-major: c0.R, c0.G, c0.B, c1.R, …,
        c8.B (index i = l(l+1)+m, SPEC section 1; ARCore's layout too).
    mode : str
        The node's mode (for the message).

    Returns
    -------
    (9, 3) float64 (row i = coefficient, column = R, G, B), or None.

    Raises
    ------
    InputError
        Neither 0 nor 27 numbers, or none in mode 'arcore'.
    """
    if not values:
        if mode == "arcore":
            raise InputError("parameter 'coefficients_rgb' is empty: mode 'arcore' reads the 27 numbers of "
                             "ARCore's getEnvironmentalHdrAmbientSphericalHarmonics there")
        return None
    if len(values) != 27:
        raise InputError(f"parameter 'coefficients_rgb' has {len(values)} numbers; give 27 (c0.R, c0.G, c0.B, "
                         f"c1.R, …, c8.B) or none")
    return np.asarray(values, dtype=np.float64).reshape(9, 3)


def sh_window_targets() -> tuple[str, ...]:
    from renderer.sh import WINDOW_TARGETS
    return WINDOW_TARGETS


def _migrate_sh_light(version: int, params: dict) -> dict:
    """Version 1 windowed the radiance (the only rule then): keep its look."""
    if version < 2:
        params.setdefault("window_for", "radiance")
    return params


def _sh_light(ctx, inputs, params):
    from renderer import sh
    mode = params["mode"]
    rgb = None          # None: a grey lighting, sh times white
    if mode == "coefficients":
        rgb = rgb_coefficients(params["coefficients_rgb"], mode)
        c = np.asarray(params["coefficients"], dtype=np.float64) if rgb is None else sh.luminance(rgb)
    elif mode == "arcore":
        from renderer.arcore import from_arcore
        rgb = from_arcore(rgb_coefficients(params["coefficients_rgb"], mode), params["arcore_main_light_direction"],
                          params["arcore_main_light_intensity"])
        c = sh.luminance(rgb)
    elif mode == "estimate":
        c, rgb = _estimate(ctx, inputs, params)
    else:
        from pathlib import Path

        from renderer.image_io import read_image
        if not params["panorama"]:
            raise InputError("parameter 'panorama' is empty: choose an equirectangular HDR panorama "
                             "or a folder of six cube-map faces")
        path = ctx.resolve(params["panorama"])
        is_dir = Path(path).is_dir()
        # the projection is kept: a turn of the light (yaw_deg) does not read the panorama again
        key = None if is_dir else ("panorama", path, file_fingerprint(path))
        got = ESTIMATES.get(key) if key is not None else None
        if got is None:
            notes = []
            if is_dir:                                      # px nx py ny pz nz faces (ARKit's frame)
                from renderer.cube_faces import cube_lighting
                rgb = cube_lighting(path)
            else:
                pano = read_image(path, max_pixels=64_000_000).rgb
                if pano.shape[1] != 2 * pano.shape[0]:
                    notes.append(f"panorama is {pano.shape[1]}×{pano.shape[0]}, not 2:1; taken as "
                                 f"equirectangular anyway")
                rgb = sh.project_equirect(pano)             # (9, 3): one projection per channel
            rgb.setflags(write=False)
            got = (rgb, notes)
            if key is not None:
                ESTIMATES.put(key, got)
        rgb = got[0]
        ctx.notes.extend(got[1])
        c = sh.luminance(rgb)
    if params["yaw_deg"]:
        c = sh.rotate_about_z(c, params["yaw_deg"])
        rgb = None if rgb is None else sh.rotate_about_z(rgb, params["yaw_deg"])
    c = c * params["intensity"]
    rgb = None if rgb is None else rgb * params["intensity"]
    if params["window"]:
        # The window is found on the luminance; the same band factors go to every
        # channel, so the RGB lighting's luminance stays the monochrome one.
        c, info = sh.window_for(c, params["window_for"])
        if info.strength > 0:
            rgb = None if rgb is None else sh.apply_window(rgb, info.factors)
            ctx.notes.append(f"windowed (band factors {np.round(info.factors, 4).tolist()}) "
                             f"to remove negative {params['window_for']}")
    if rgb is None:
        rgb = c[:, None] * np.ones(3)
    return {"sh": c, "sh_rgb": rgb}


register(NodeSchema(
    type_id="sh_light", title="SH Lighting", category="Lighting",
    description="Order-3 SH lighting, monochrome (sh, for the shadow and reflection layers and networks) and "
                "RGB (sh_rgb, the colour layer's; its Rec. 709 luminance is sh): estimated from the photo (its "
                "pixels completed by a prior learnt from real panoramas, nets/light_prior.py; the colour is the "
                "photo's grey-world tint), entered as 9 coefficients (grey) or 27 RGB ones, converted from "
                "ARCore's Environmental HDR estimate (renderer/arcore.py), or projected per channel from an "
                "HDR panorama. Yaw, intensity and the window act on both alike.",
    execute=_sh_light,
    inputs=(Port("background", PortType.IMAGE, "the photo (mode estimate)", optional=True),
            Port("camera", PortType.CAMERA, "the photo's camera (mode estimate)", optional=True)),
    outputs=(Port("sh", PortType.SH, "9 SH coefficients (luminance), world frame (Z up)"),
             Port("sh_rgb", PortType.SH_RGB, "9 × 3 RGB SH coefficients (row i = l(l+1)+m, columns R, G, B), "
                  "world frame; their luminance is sh")),
    params=(Param("mode", "choice", "coefficients", "where the lighting comes from: estimate (from the photo "
                  "and its camera), coefficients, panorama, arcore (ARCore's Environmental HDR spherical "
                  "harmonics in coefficients_rgb)", choices=("coefficients", "panorama", "estimate", "arcore")),
            Param("coefficients", "floats", DEFAULT_COEFFICIENTS, "c[0..8], i = l(l+1)+m (mode coefficients, "
                  "a grey light; ignored when coefficients_rgb is given)", length=9),
            Param("panorama", "path", "", "equirectangular HDR panorama, Blender's orientation, or a folder of six "
                  "cube-map faces px nx py ny pz nz (ARKit's / OpenGL's frame, +Y up) (mode panorama)"),
            Param("yaw_deg", "float", 0.0, "rotate the lighting about +Z (degrees, counter-clockwise from above)", -360.0, 360.0),
            Param("intensity", "float", 1.0, "multiplies the lighting", 0.0, 1e6),
            Param("window", "bool", True, "window the SH so that window_for is nowhere negative (SPEC §1; the "
                  "window is found on the luminance and applied to every channel)"),
            Param("window_for", "choice", "irradiance", "what the window keeps non-negative: irradiance (what "
                  "every rendered layer integrates; the weakest window, usually none for a real scene) or "
                  "radiance (the dataset's rule, and version-1 graphs')", choices=sh_window_targets()),
            Param("prior", "path", "", "lighting prior file for mode estimate (empty: the shipped "
                  "resources/models/light_prior.npz)"),
            Param("light_azimuth", "choice", "estimate", "mode estimate: where around the camera the light is: "
                  "'estimate' (from the photo alone, which seldom shows it: docs/lighting.md) or 'given' "
                  "(light_azimuth_deg, read off a shadow in the photo: the viewer's sun handle and Ctrl+Shift-drag "
                  "along a shadow set it)", choices=LIGHT_AZIMUTH),
            Param("light_azimuth_deg", "float", 0.0, "mode estimate, light_azimuth 'given': the light's azimuth, "
                  "degrees counter-clockwise from +X seen from above (world frame)", -360.0, 360.0),
            Param("aligned_prior", "path", "", "the aligned lighting prior for light_azimuth 'given' (empty: the "
                  "shipped resources/models/light_prior_aligned.npz; neucomp lighting fit --aligned)"),
            Param("coefficients_rgb", "floats", [], "RGB SH, 27 numbers coefficient-major: c0.R, c0.G, c0.B, "
                  "c1.R, …, c8.B (mode coefficients: empty means the grey coefficients above; mode arcore: "
                  "ARCore's getEnvironmentalHdrAmbientSphericalHarmonics in its basis and frame, converted as "
                  "renderer/arcore.py documents: ARCore's up becomes +Z, its −Z +Y; a camera that faced "
                  "elsewhere needs yaw_deg)"),
            Param("arcore_main_light_direction", "floats", [0.0, 1.0, 0.0], "mode arcore: "
                  "getEnvironmentalHdrMainLightDirection, towards the light, ARCore's world frame (+Y up)",
                  length=3),
            Param("arcore_main_light_intensity", "floats", [0.0, 0.0, 0.0], "mode arcore: "
                  "getEnvironmentalHdrMainLightIntensity (linear R, G, B); added to the ambient SH as a distant "
                  "light (0: the ambient light alone)", 0.0, 1e9, length=3)),
    file_params=("panorama", "prior", "aligned_prior"),
    version=2,
    migrate=_migrate_sh_light,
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
