"""Example Neucomp node plugin: two image nodes declared beside their ``execute``.

Each node is a function decorated with :func:`nodes.api.node`: ports,
parameters (with their ranges and units) and the function that runs it sit
together.  Type ids are saved in graph files: never rename one; bump
``version`` (and give ``migrate``) when a parameter changes meaning.
"""
from __future__ import annotations

import numpy as np

from nodes.api import Param, Port, PortType, PortValueError, node


@node("example_gain", title="Gain (example plugin)", category="Examples",
      inputs=(Port("image", PortType.IMAGE, "the picture"),),
      outputs=(Port("image", PortType.IMAGE, "the picture times the gain"),),
      params=(Param("gain", float, default=1.0, min=0.0, max=4.0, unit="×",
                    description="the factor every channel is multiplied by"),
              Param("stops", float, default=0.0, min=-10.0, max=10.0, unit="EV",
                    description="more gain in photographic stops: × 2^stops"),),
      bypass={"image": "image"})
def gain(ctx, inputs, params):
    """Multiplies an image by a factor (and by 2^stops), in linear light."""
    image = inputs["image"]
    if image.ndim != 3 or image.shape[2] != 3:
        raise PortValueError("image", f"has shape {image.shape}, expected (H, W, 3)")
    factor = np.float32(params["gain"] * 2.0 ** params["stops"])
    return {"image": image * factor}


@node("example_tint", title="Tint (example plugin)", category="Examples",
      inputs=(Port("image", PortType.IMAGE, "the picture"),),
      outputs=(Port("image", PortType.IMAGE, "the tinted picture"),),
      params=(Param("colour", "floats", [1.0, 0.9, 0.8], "R, G, B factors", 0.0, 4.0, length=3),
              Param("mode", str, choices=("multiply", "screen"), description="how the tint is applied")),
      bypass={"image": "image"})
def tint(ctx, inputs, params):
    """Tints an image: multiplies each channel by a factor, or screens it."""
    image, colour = inputs["image"], np.asarray(params["colour"], np.float32)
    if params["mode"] == "multiply":
        return {"image": image * colour}
    return {"image": 1.0 - (1.0 - image) * (1.0 - np.clip(colour - 1.0, 0.0, 1.0))}
