"""Turning an :class:`~nodes.graph.Override` into a port value."""
from __future__ import annotations

import numpy as np

from renderer.errors import InputError

from .paths import resolve_path
from .types import PortType


def load_override(ov, port_type: PortType, base_dir: str | None):
    """The value an override gives a port of ``port_type``.

    Files: an image or mask port reads the image (a mask takes the file's
    alpha when it has one, else its first channel); a stack port reads an EXR
    layer stack.  Constants: 1 or 3 numbers give a 1×1 image that broadcasts;
    1 number gives a 1×1 mask; 9 numbers give SH lighting; 27 numbers give
    RGB SH lighting (9, 3), coefficient-major: c0.R, c0.G, c0.B, c1.R, ….

    Raises
    ------
    InputError
        When the file cannot be read or the override does not fit the port.
    """
    if ov.kind == "file":
        path = resolve_path(ov.path, base_dir)
        if port_type in (PortType.IMAGE, PortType.MASK):
            from renderer.image_io import read_image
            img = read_image(path)
            if port_type == PortType.IMAGE:
                return img.rgb
            chan = img.alpha if img.alpha is not None else img.rgb[..., 0]
            return np.ascontiguousarray(chan[..., None], dtype=np.float32)
        if port_type == PortType.STACK:
            from renderer.layer_stack import read_layer_stack
            return read_layer_stack(path).spec_layers()   # SPEC §3 names under either layer-name scheme
        raise InputError(f"a {port_type.value} output cannot be overridden by a file")
    values = np.asarray(ov.value, dtype=np.float64)
    if port_type == PortType.IMAGE and values.size in (1, 3):
        return np.broadcast_to(values.astype(np.float32), (3,)).reshape(1, 1, 3).copy()
    if port_type == PortType.MASK and values.size == 1:
        return values.astype(np.float32).reshape(1, 1, 1)
    if port_type == PortType.SH and values.size == 9:
        return values
    if port_type == PortType.SH_RGB and values.size == 27:
        return values.reshape(9, 3)
    raise InputError(f"a constant of {values.size} number(s) does not fit a {port_type.value} output "
                     "(image: 1 or 3, mask: 1, sh: 9, sh_rgb: 27, coefficient-major c0.R, c0.G, c0.B, c1.R, …)")
