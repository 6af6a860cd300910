"""The camera node: the photo's pinhole camera (SPEC section 1).

Version 2 adds ``mode``.  ``manual``: the four parameters are the camera (as
version 1).  ``auto``: the field of view, pitch and roll come from the photo
(``photo`` input, load_image's ``info``: EXIF, then lines; see
:mod:`renderer.camera_estimate`); a value the photo cannot give, and the
height (which no photo gives), is the parameter's, with a note saying so.
The ``info`` output records the camera used and where each value came from
(the export node writes it into the EXR header).  Version-1 graphs load as
``manual``, so they render exactly as before.
"""
from __future__ import annotations

from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

CAMERA_PARAMS = ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg")
#: the parameters an edit of which makes an auto camera manual (app/commands.py)
MANUAL_PARAMS = CAMERA_PARAMS

#: node id -> the values an auto camera last used (``{param: value}``), so that
#: switching it to manual can keep the camera where it was (app/commands.py)
LAST_AUTO: dict[str, dict[str, float]] = {}


def values_in_use(node_id: str, params: dict) -> dict[str, float]:
    """The four camera values a camera node uses: its parameters in manual mode;
    in auto mode those its last evaluation took from the photo (:data:`LAST_AUTO`),
    or its parameters before any evaluation.  For code that draws with the
    camera outside an evaluation (the app's horizon overlay and placement)."""
    values = {k: float(params[k]) for k in CAMERA_PARAMS}
    if params.get("mode") == "auto":
        values.update(LAST_AUTO.get(node_id, {}))
    return values


def _migrate_camera(version: int, params: dict) -> dict:
    """Version 1 had no mode: its four values were the camera."""
    if version < 2:
        params.setdefault("mode", "manual")
    return params


def _estimate(info):
    """The :class:`~renderer.camera_estimate.CameraEstimate` of the photo in ``info`` (memoised on it)."""
    from renderer.camera_estimate import estimate_camera
    key = "_camera_estimate"
    est = info.get(key)
    if est is None:
        est = estimate_camera(info["rgb"], info.get("exif"))
        info[key] = est
    return est


def _camera(ctx, inputs, params):
    from renderer.camera import PhotoCamera
    values = {k: float(params[k]) for k in CAMERA_PARAMS}
    sources = dict.fromkeys(CAMERA_PARAMS, "manual")
    estimate = None
    if params["mode"] == "auto":
        info = inputs.get("photo")
        if info is None:
            ctx.notes.append("auto: no photo is connected (input 'photo'); the node's own values are used")
        else:
            est = _estimate(info)
            estimate = est.to_json(info.get("path", ""))
            got = {"fov_y_deg": est.fov_y_deg, "pitch_deg": est.pitch_deg, "roll_deg": est.photo_camera_roll()}
            used, kept = [], []
            for name, value in got.items():
                if value is None:
                    why = est.reasons.get("roll_deg" if name == "roll_deg" else name, "not given")
                    kept.append(f"{name} {values[name]:g} (the photo does not give it: {why})")
                else:
                    values[name] = float(value)
                    sources[name] = est.sources.get(name, "lines")
                    used.append(f"{name} {value:.2f} ({sources[name]})")
            if used:
                ctx.notes.append("auto: " + ", ".join(used) + f"; height_mm {values['height_mm']:g} (manual)")
            for text in kept:
                ctx.notes.append("auto: the node's " + text)
            LAST_AUTO[ctx.node_id] = dict(values)
    cam = PhotoCamera(**values).validate()
    info_out = {"camera": cam.to_dict(), "mode": params["mode"], "sources": sources, "estimate": estimate}
    return {"camera": cam, "info": info_out}


register(NodeSchema(
    type_id="camera", title="Camera", category="Scene",
    description="The photo's camera: vertical FOV, height above the floor, pitch down from horizontal, roll (SPEC §1). "
                "mode auto takes FOV, pitch and roll from the photo (EXIF, then its lines' vanishing points; "
                "neucomp camera); values the photo cannot give, and the height, are the node's. "
                "Editing a value in the app makes the node manual.",
    execute=_camera,
    version=2,
    migrate=_migrate_camera,
    inputs=(Port("photo", PortType.PHOTO_INFO, "the photo (load_image's info output), read in auto mode",
                 optional=True),),
    outputs=(Port("camera", PortType.CAMERA, "pinhole camera looking at the floor origin"),
             Port("info", PortType.CAMERA_INFO, "the camera used and where each value came from (for the EXR header)")),
    params=(Param("fov_y_deg", "float", 47.0, "vertical field of view (degrees)", 1.0, 170.0),
            Param("height_mm", "float", 650.0, "camera height above the floor (mm)", 1.0, 1e6),
            Param("pitch_deg", "float", 28.44, "pitch down from horizontal (degrees)", -89.0, 89.0),
            Param("roll_deg", "float", 0.0, "roll about the optical axis (degrees; + turns the horizon anticlockwise)",
                  -180.0, 180.0),
            Param("mode", "choice", "auto", "auto: FOV, pitch and roll from the photo (EXIF and lines) where it "
                  "gives them; manual: the values above", choices=("auto", "manual"))),
))
