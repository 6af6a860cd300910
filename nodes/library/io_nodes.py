"""Nodes that read and write files: photos, layer stacks, images, and the viewer."""
from __future__ import annotations

import numpy as np

from renderer.errors import InputError
from renderer.layer_names import LAYER_NAME_SCHEMES
from renderer.layer_precision import PRECISIONS

from ..errors import GraphError, PortValueError
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

MEGAPIXEL = 1_000_000
#: Photos more elongated than this (long side : short side) are refused: the
#: network grid keeps the aspect ratio, and a 4000 x 2 strip is no photo.
MAX_PHOTO_ASPECT = 16.0


def _load_image(ctx, inputs, params):
    from renderer.image_io import probe_image, read_image
    if not params["path"]:
        raise InputError("parameter 'path' is empty: choose a photo")
    path = ctx.resolve(params["path"])
    max_pixels = int(params["max_megapixels"] * MEGAPIXEL)
    from renderer.video import is_video
    if is_video(path):
        return _load_video_frame(ctx, path, params, max_pixels)
    info = probe_image(path)   # the header alone: nothing is decoded before the limits are checked
    pixels = info.width * info.height
    if pixels > max_pixels and not params["downscale"] and info.width > 0 and info.height > 0:
        node = getattr(ctx, "node_id", None) or "photo"
        raise InputError(f"{path} is {info.width} x {info.height} pixels ({pixels / MEGAPIXEL:.1f} megapixels), "
                         f"more than the limit of {params['max_megapixels']:g} megapixels of Load Image "
                         f"'{node}'; it was not loaded (raise max_megapixels or switch on downscale: "
                         f"neucomp run ... --set {node}.max_megapixels=N or --set {node}.downscale=true)")
    img = read_image(path, max_pixels=max_pixels, downscale=params["downscale"], max_aspect=MAX_PHOTO_ASPECT)
    if params.get("colourspace", "auto") != "auto":
        img.rgb = _input_space(img, path, params["colourspace"])
    alpha = img.alpha if img.alpha is not None else np.ones(img.rgb.shape[:2], np.float32)
    from renderer.exif_camera import read_exif_fov
    photo_info = {"path": str(path), "rgb": img.rgb, "exif": read_exif_fov(path),
            "size": (int(info.width), int(info.height))}
    return {"image": img.rgb, "alpha": np.ascontiguousarray(alpha[..., None], dtype=np.float32), "info": photo_info}


def _input_space(img, path, space: str) -> np.ndarray:
    """The photo's values read as ``space`` and converted to the working space
    (renderer/colour_management.py): an integer file's encoded values (the sRGB
    decoding of read_image undone), a float file's values as stored."""
    from pathlib import Path

    from renderer.colour import linear_to_srgb
    from renderer.colour_management import to_working
    is_float = Path(str(path)).suffix.lower() in (".exr", ".hdr") or img.source_bits == 32
    stored = img.rgb if is_float else linear_to_srgb(img.rgb)
    return to_working(stored, space)


def _load_video_frame(ctx, path, params, max_pixels):
    """Load Image on a movie: frame ``params['frame']`` (1-based), decoded by PyAV (renderer/video.py)."""
    import cv2
    from renderer.colour import srgb_to_linear
    from renderer.image_io import check_aspect
    from renderer.video import read_video_frame
    try:   # the size from the header, before decoding
        code = read_video_frame(path, int(params["frame"]), None if params["downscale"] else max_pixels)
    except InputError as exc:
        node = getattr(ctx, "node_id", None) or "photo"
        raise InputError(f"{exc} (Load Image '{node}': raise max_megapixels or switch on downscale)"
                         if "megapixels" in str(exc) else str(exc)) from None
    h, w = code.shape[:2]
    check_aspect(str(path), w, h, MAX_PHOTO_ASPECT)
    if params.get("colourspace", "auto") != "auto":
        from renderer.colour_management import to_working
        rgb = to_working(code.astype(np.float32) / 255.0, params["colourspace"])
    else:
        rgb = srgb_to_linear(code.astype(np.float32) / 255.0).astype(np.float32)
    if w * h > max_pixels:                       # downscale (a larger one was refused above)
        s = (max_pixels / float(w * h)) ** 0.5
        rgb = cv2.resize(rgb, (max(1, int(w * s)), max(1, int(h * s))), interpolation=cv2.INTER_AREA)
    rgb = np.ascontiguousarray(rgb, dtype=np.float32)
    photo_info = {"path": str(path), "rgb": rgb, "exif": None, "size": (int(w), int(h)),
                  "frame": int(params["frame"])}
    return {"image": rgb, "alpha": np.ones(rgb.shape[:2] + (1,), np.float32), "info": photo_info}


LOAD_IMAGE = register(NodeSchema(
    type_id="load_image", title="Load Image", category="Input",
    description="Reads a photo (PNG, JPEG, TIFF, HEIF, EXR, HDR), or one frame of a video (MP4, MOV, MKV, AVI, "
                "WebM, MXF, through PyAV), into linear float RGB; 8/16-bit files are sRGB-decoded and turned "
                "upright (EXIF orientation; HEIF's own rotation and mirroring). "
                "Only regular files are read; the size and aspect ratio (at most 16:1) are checked from the "
                "header before decoding.",
    execute=_load_image,
    outputs=(Port("image", PortType.IMAGE, "the photo, linear RGB"),
             Port("alpha", PortType.MASK, "the file's alpha, or 1 where it has none"),
             Port("info", PortType.PHOTO_INFO, "the file's path, its EXIF field of view and the decoded photo at "
                  "full resolution (never proxied), for the camera node's auto mode")),
    params=(Param("path", "path", "", "image file (relative to the graph file, or $RESOURCES/...)"),
            Param("max_megapixels", "float", 64.0, "refuse (or downscale) images larger than this", 0.01, 1000.0),
            Param("downscale", "bool", False, "downscale images over the limit instead of refusing them"),
            Param("colourspace", "str", "auto", "what the file's values are (an OpenColorIO studio-config colour "
                  "space: 'sRGB Encoded Rec.709 (sRGB)', 'ACEScg', 'ARRI LogC3 (EI800)', …); converted to the "
                  "working space, linear Rec.709. auto: 8/16-bit files are sRGB, float files linear Rec.709"),
            Param("frame", "int", 1, "the frame of a video file to read (1 = the first; batch replay sets it "
                  "per frame); ignored for images", 1, 10_000_000)),
    file_params=("path",),
    proxy_outputs=("image", "alpha"),
))


def _load_stack(ctx, inputs, params):
    from renderer.layer_stack import read_layer_stack
    if not params["path"]:
        raise InputError("parameter 'path' is empty: choose an EXR layer stack")
    stack = read_layer_stack(ctx.resolve(params["path"]))
    return {"stack": stack.spec_layers()}


register(NodeSchema(
    type_id="load_stack", title="Load Layer Stack", category="Input",
    description="Reads a multi-layer EXR (SPEC §4 names) into a layer stack. The layers come out under their "
                "SPEC §3 names (B, S, C_sh3, …) whichever layer names the file has (its header's layer_names: "
                "a descriptive stack's background is B); other layers under their own names.",
    execute=_load_stack,
    outputs=(Port("stack", PortType.STACK, "every layer of the file by name"),),
    params=(Param("path", "path", "", "EXR file"),),
    file_params=("path",),
))


def _save_image(ctx, inputs, params):
    from renderer.image_io import write_image
    if not params["path"]:
        raise InputError("parameter 'path' is empty: choose where to save")
    alpha = inputs.get("alpha")
    write_image(ctx.resolve(params["path"]), inputs["image"], None if alpha is None else alpha[..., 0],
                bit_depth=params["bit_depth"])
    return {}


register(NodeSchema(
    type_id="save_image", title="Save Image", category="Output",
    description="Writes an image: PNG/JPEG/TIFF sRGB-encoded and clipped, EXR linear float.",
    execute=_save_image, output_node=True, cacheable=False,
    inputs=(Port("image", PortType.IMAGE, "image to write"),
            Port("alpha", PortType.MASK, "optional alpha channel", optional=True)),
    params=(Param("path", "path", "out/composite.png", "output file; the extension picks the format"),
            Param("bit_depth", "int", 8, "PNG bit depth (8 or 16)", 8, 16)),
))

#: input port → layer name in the exported stack (SPEC §3 names; stored under
#: :data:`renderer.layer_stack.DESCRIPTIVE_NAMES` when ``layer_names`` is descriptive).
EXPORT_LAYERS = (("composite", "composite"), ("background", "B"), ("shadow", "S"), ("reflection", "R"),
                 ("colour", "C"), ("alpha", "A"), ("mask", "M"))
#: What Export Layer Stack's ``layer_names`` may say.
LAYER_NAME_CHOICES = LAYER_NAME_SCHEMES


def sh_metadata(sh, sh_rgb, notes: list[str] | None = None) -> dict:
    """The lighting keys of an exported stack's header.

    Parameters
    ----------
    sh : (9,) float or None
        Monochrome lighting (luminance), world frame.
    sh_rgb : (9, 3) float or None
        RGB lighting of the colour layer, world frame, columns R, G, B.
    notes : list of str, optional
        Receives a note when ``sh`` is not the luminance of ``sh_rgb``.

    Returns
    -------
    dict
        ``sh_coefficients``: the 9 luminance coefficients (``sh``, or the
        luminance of ``sh_rgb`` when only it is given); ``sh_rgb``: 27 floats,
        coefficient-major (c0.R, c0.G, c0.B, c1.R, …), and ``sh_arcore``: the
        same lighting in ARCore's basis and frame (:func:`renderer.arcore.to_arcore`,
        the layout of ``getEnvironmentalHdrAmbientSphericalHarmonics``), when
        ``sh_rgb`` is given.  Empty when neither is.
    """
    from renderer.sh import luminance
    out: dict = {}
    rgb = None if sh_rgb is None else np.asarray(sh_rgb, dtype=np.float64).reshape(9, 3)
    if sh is not None:
        out["sh_coefficients"] = [float(v) for v in np.asarray(sh, dtype=np.float64).reshape(9)]
    elif rgb is not None:
        out["sh_coefficients"] = [float(v) for v in luminance(rgb)]
    if rgb is not None:
        from renderer.arcore import to_arcore
        out["sh_rgb"] = [float(v) for v in rgb.reshape(-1)]
        out["sh_arcore"] = [float(v) for v in to_arcore(rgb)]
        gap = float(np.max(np.abs(luminance(rgb) - np.asarray(out["sh_coefficients"]))))
        if notes is not None and gap > 1e-6 * max(1.0, max(abs(v) for v in out["sh_coefficients"])):
            notes.append(f"sh is not the luminance of sh_rgb (they differ by up to {gap:.3g})")
    return out


def camera_metadata(info: dict) -> dict:
    """The ``camera`` key of an exported stack's header, from the camera node's ``info`` output.

    Returns
    -------
    dict
        ``fov_y_deg``, ``height_mm``, ``pitch_deg``, ``roll_deg`` (the camera
        used, :class:`~renderer.camera.PhotoCamera`'s conventions), ``mode``
        (``auto`` or ``manual``) and ``sources`` (value -> ``exif``, ``lines``
        or ``manual``); with ``estimate`` (the ``neucomp camera`` JSON of the
        photo) in auto mode.
    """
    out = {k: float(v) for k, v in info["camera"].items()}
    out["mode"] = info["mode"]
    out["sources"] = dict(info["sources"])
    if info.get("estimate") is not None:
        out["estimate"] = info["estimate"]
    return out


def _export_stack(ctx, inputs, params):
    from renderer.layer_stack import write_layer_stack
    if not params["path"]:
        raise InputError("parameter 'path' is empty: choose where to export")
    layers: dict[str, np.ndarray] = {}
    for port in ("stack", "masks"):
        if inputs.get(port):
            layers.update(inputs[port])
    for port, name in EXPORT_LAYERS:
        if inputs.get(port) is not None:
            layers[name] = inputs[port]
    if not layers:
        raise InputError("nothing to export: connect at least one layer")
    shapes = {name: a.shape[:2] for name, a in layers.items()}
    full = max(shapes.values(), key=lambda s: s[0] * s[1])
    for name, a in list(layers.items()):
        if a.shape[:2] == (1, 1):
            layers[name] = np.ascontiguousarray(np.broadcast_to(a, full + a.shape[2:]), dtype=np.float32)
        elif a.shape[:2] != full:
            if not params["resample"]:
                port = next((p for p, n in EXPORT_LAYERS if n == name), "stack")
                raise PortValueError(port, f"layer '{name}' is {a.shape[1]}×{a.shape[0]}, the stack is "
                                           f"{full[1]}×{full[0]} (switch on 'resample')")
            from renderer.realtime import upsample
            layers[name] = np.ascontiguousarray(upsample(a, full[1], full[0]), dtype=np.float32)
    metadata = {"generator": "neucomp export_stack", "node": ctx.node_id}
    metadata.update(sh_metadata(inputs.get("sh"), inputs.get("sh_rgb"), ctx.notes))
    if inputs.get("camera_info") is not None:
        metadata["camera"] = camera_metadata(inputs["camera_info"])
    objects = getattr(inputs.get("masks"), "objects", None)
    if objects:
        metadata["objects"] = objects
    if ctx.graph_document is not None:
        metadata["graph"] = ctx.graph_document()
    scheme = params["layer_names"]
    if scheme == "descriptive" and ctx.notes is not None:
        _note_letter_like(layers, ctx.notes)
    write_layer_stack(ctx.resolve(params["path"]), layers, metadata,
                      default_layer="composite" if "composite" in layers else None,
                      precision=params["precision"], layer_names=scheme)
    return {}


def _note_letter_like(layers: dict, notes: list[str]) -> None:
    """A note for layers (from the ``stack`` / ``masks`` ports) that keep a name a
    flat channel list confuses with a channel or a Nuke layer under descriptive names."""
    from renderer.layer_names import RESERVED_LAYER_NAMES, file_layer_name
    odd = sorted(n for n in (file_layer_name(k, "descriptive") for k in layers)
                 if len(n) == 1 or n in RESERVED_LAYER_NAMES)
    if odd:
        notes.append(f"layers {', '.join(odd)} keep their names (no descriptive name is known for them); a "
                     f"one-letter or Nuke built-in layer name may be read as a channel")


def _migrate_export_stack(version: int, params: dict) -> dict:
    """Version 1 had ``half`` (bool, default false: every layer 32-bit float;
    true: the per-basis layers half, the rest float).  It keeps its meaning:
    ``precision`` ``float`` for false or absent, ``half_basis`` for true; a
    graph saved without ``half`` asked for version 1's default, float.
    Versions 1 and 2 wrote the paper's letters (``B``, ``S``, ``C_sh3``, …):
    they load with ``layer_names`` ``letters``, so a saved graph keeps writing
    the layer names its users' scripts read (version 3's default is
    ``descriptive``)."""
    if version < 3:
        params.setdefault("layer_names", "letters")
    if version < 2:
        half = params.pop("half", False)
        if not isinstance(half, bool):
            raise GraphError(f"an export_stack node of version 1: parameter 'half' must be true or false, "
                             f"got {half!r}")
        params.setdefault("precision", "half_basis" if half else "float")
    return params


def retired_param(type_id: str, name: str, value) -> tuple[str, object, str] | None:
    """A parameter an older version of a node type had, as ``--set`` may still name it.

    Parameters
    ----------
    type_id : str
        The node's type.
    name : str
        The parameter named.
    value : Any
        The value given (a JSON value).

    Returns
    -------
    (str, Any, str) or None
        The current parameter, its value meaning the same, and a note telling
        the user so; None when ``name`` is not a retired parameter of ``type_id``.
    """
    if type_id == "export_stack" and name == "half" and isinstance(value, bool):
        new = "half_basis" if value else "float"
        return "precision", new, (f"'half' is retired (export_stack version 2): {name}={str(value).lower()} "
                                  f"is precision={new}; set 'precision' instead (auto, half, float, half_basis)")
    return None


register(NodeSchema(
    type_id="export_stack", title="Export Layer Stack", category="Output",
    description="Writes every connected layer into one multi-layer EXR that Nuke, Natron and Blender read; "
                "the header records the lighting (sh_coefficients, and sh_rgb when connected), the objects "
                "(name, id, mask layer and placement of each, with masks connected), the graph and "
                "the node (keys of neucomp_metadata, each also as its own neucomp_<key> attribute).",
    execute=_export_stack, output_node=True, cacheable=False,
    inputs=(Port("composite", PortType.IMAGE, "final image (also the file's default RGB)", optional=True),
            Port("background", PortType.IMAGE, "layer background (letters: B)", optional=True),
            Port("shadow", PortType.MASK, "layer shadow (letters: S)", optional=True),
            Port("reflection", PortType.IMAGE, "layer reflection (letters: R)", optional=True),
            Port("colour", PortType.IMAGE, "layer colour (letters: C)", optional=True),
            Port("alpha", PortType.MASK, "layer matte, channel A (letters: A)", optional=True),
            Port("mask", PortType.MASK, "layer reflection_mask (letters: M)", optional=True),
            Port("stack", PortType.STACK, "further layers (e.g. the PRT per-basis layers, C_sh3 stored as "
                 "colour_sh3 under descriptive names)", optional=True),
            Port("masks", PortType.STACK, "the objects' mattes: mask_<object> per object and the id layer "
                 "(the PRT Render node's masks)", optional=True),
            Port("sh", PortType.SH, "lighting recorded in the header (sh_coefficients, 9 floats)", optional=True),
            Port("sh_rgb", PortType.SH_RGB, "RGB lighting of the colour layer recorded in the header (sh_rgb, "
                 "27 floats, coefficient-major: c0.R, c0.G, c0.B, c1.R, …)", optional=True),
            Port("camera_info", PortType.CAMERA_INFO, "the camera used, recorded in the header (camera: its four "
                 "values, mode, and where each value came from)", optional=True)),
    version=3, migrate=_migrate_export_stack,
    params=(Param("path", "path", "out/layers.exr", "output EXR file"),
            Param("precision", "choice", "auto",
                  "how the layers are stored: auto: each layer 16-bit half when its values fit the half range "
                  "(|v| <= 65504), else 32-bit float; half: every layer half; float: every layer float; "
                  "half_basis: the per-basis layers half, the rest float (version 1's half: true). The id layer "
                  "is always float (exact object indices). Recorded in the header as precision",
                  choices=PRECISIONS),
            Param("layer_names", "choice", "descriptive",
                  "the stack's layer names: descriptive: background, shadow, reflection, colour, matte, "
                  "reflection_mask, colour_sh3, shadow_numerator_sh0, … (no layer reads as a channel letter in "
                  "a flat channel list); letters: the paper's B, S, R, C, A, M, C_sh3, Sdiffn_sh0, … (versions "
                  "1 and 2, which load as letters). composite, mask_<object> and id are the same in both. "
                  "Recorded in the header as layer_names",
                  choices=LAYER_NAME_CHOICES),
            Param("resample", "bool", True, "resample network-resolution layers bilinearly to the composite's size")),
))


def _viewer(ctx, inputs, params):
    return {"image": inputs["image"]}


register(NodeSchema(
    type_id="viewer", title="Viewer", category="Output",
    description="What the viewer shows (and what batch replay writes when a graph has no Save Image).",
    execute=_viewer, output_node=True,
    inputs=(Port("image", PortType.IMAGE, "image to show"),),
    outputs=(Port("image", PortType.IMAGE, "the same image"),),
))
