"""The camera node: the photo's pinhole camera (SPEC section 1)."""
from __future__ import annotations

from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType


def _camera(ctx, inputs, params):
    from renderer.camera import PhotoCamera
    cam = PhotoCamera(params["fov_y_deg"], params["height_mm"], params["pitch_deg"], params["roll_deg"]).validate()
    return {"camera": cam}


register(NodeSchema(
    type_id="camera", title="Camera", category="Scene",
    description="The photo's camera: vertical FOV, height above the floor, pitch down from horizontal, roll (SPEC §1).",
    execute=_camera,
    outputs=(Port("camera", PortType.CAMERA, "pinhole camera looking at the floor origin"),),
    params=(Param("fov_y_deg", "float", 47.0, "vertical field of view (degrees)", 1.0, 170.0),
            Param("height_mm", "float", 650.0, "camera height above the floor (mm)", 1.0, 1e6),
            Param("pitch_deg", "float", 28.44, "pitch down from horizontal (degrees)", -89.0, 89.0),
            Param("roll_deg", "float", 0.0, "roll about the optical axis (degrees; + turns the horizon anticlockwise)",
                  -180.0, 180.0)),
))
