"""Port types of the node graph and the runtime check of their values.

Arrays follow SPEC section 1: float32, linear light, ``(H, W, C)``, row 0 at
the top.  A constant layer may be ``(1, 1, C)``: it broadcasts against full
layers.
"""
from __future__ import annotations

from enum import Enum
from typing import Any

import numpy as np


class PortType(str, Enum):
    IMAGE = "image"          #: (H, W, 3) float32, linear RGB
    MASK = "mask"            #: (H, W, 1) float32 (alpha, shadow, reflection mask)
    FEATURES = "features"    #: (H, W, K) float32 latent features
    SH = "sh"                #: (9,) float64 monochrome SH lighting
    SH_RGB = "sh_rgb"        #: (9, 3) float64 RGB SH lighting: row i = l(l+1)+m, column = R, G, B
    STACK = "stack"          #: dict name -> (H, W, C) float32 layers (a layer stack)
    CAMERA = "camera"        #: renderer.camera.PhotoCamera
    OBJECT = "object"        #: renderer.objects.Mesh
    PLACEMENT = "placement"  #: object placement on the floor
    SCENE = "scene"          #: tuple of renderer.multi_object.PlacedObject (several objects)
    LAYERS = "layers"        #: PRT render result (per-basis layers)
    PHOTO_INFO = "photo_info"    #: dict: path, rgb (the decoded photo, never proxied), exif (renderer.exif_camera.ExifFov)
    CAMERA_INFO = "camera_info"  #: dict: the camera used (PhotoCamera.to_dict), mode, per-value sources, estimate
    ANY = "any"              #: accepts every type (viewer)


#: colour of each type in the node editor (R, G, B): a Nuke-like palette.
TYPE_COLOURS = {
    PortType.IMAGE: (230, 200, 60), PortType.MASK: (170, 170, 170),
    PortType.FEATURES: (160, 90, 200), PortType.SH: (80, 180, 230), PortType.SH_RGB: (110, 215, 205),
    PortType.STACK: (230, 120, 60), PortType.CAMERA: (90, 200, 120),
    PortType.OBJECT: (220, 90, 90), PortType.PLACEMENT: (220, 150, 150), PortType.SCENE: (235, 110, 70),
    PortType.LAYERS: (240, 160, 200), PortType.PHOTO_INFO: (200, 170, 90), PortType.CAMERA_INFO: (60, 150, 90),
    PortType.ANY: (255, 255, 255),
}


def compatible(source: PortType, target: PortType) -> bool:
    """Whether an output of type ``source`` may feed an input of type ``target``."""
    return source == target or target == PortType.ANY


def check_value(port_type: PortType, value: Any) -> str | None:
    """Return a description of what is wrong with ``value`` for ``port_type``,
    or None when it fits.  Only arrays are checked structurally; objects of
    renderer types are trusted."""
    if port_type in (PortType.IMAGE, PortType.MASK, PortType.FEATURES):
        if not isinstance(value, np.ndarray):
            return f"expected an array, got {type(value).__name__}"
        if value.ndim != 3:
            return f"expected an (H, W, C) array, got shape {value.shape}"
        want = {PortType.IMAGE: 3, PortType.MASK: 1}.get(port_type)
        if want is not None and value.shape[2] != want:
            return f"expected {want} channel(s), got {value.shape[2]}"
        if value.dtype != np.float32:
            return f"expected float32, got {value.dtype}"
        return None
    if port_type == PortType.SH:
        arr = np.asarray(value)
        if arr.shape != (9,):
            return f"expected 9 SH coefficients, got shape {arr.shape}"
        if not np.all(np.isfinite(arr)):
            return "SH coefficients are not finite"
        return None
    if port_type == PortType.SH_RGB:
        arr = np.asarray(value)
        if arr.shape != (9, 3):
            return f"expected 9 × 3 RGB SH coefficients, got shape {arr.shape}"
        if not np.all(np.isfinite(arr)):
            return "RGB SH coefficients are not finite"
        return None
    if port_type == PortType.SCENE:
        if not isinstance(value, tuple):
            return f"expected a tuple of placed objects, got {type(value).__name__}"
        return None
    if port_type == PortType.STACK:
        if not isinstance(value, dict):
            return f"expected a layer dict, got {type(value).__name__}"
        return None
    return None
