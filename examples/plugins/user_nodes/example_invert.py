"""An example user node file: put a copy in ``~/.config/neucomp/nodes/`` (or a
folder of ``$NEUCOMP_NODE_PATH``) and Neucomp loads it on start; nothing to
install.  A file that fails to import is reported by ``neucomp nodes`` and skipped."""
from __future__ import annotations

import numpy as np

from nodes.api import Param, Port, PortType, node


@node("example_invert", title="Invert (example user node)", category="Examples",
      inputs=(Port("mask", PortType.MASK, "a mask"),),
      outputs=(Port("mask", PortType.MASK, "1 − mask, times the amount"),),
      params=(Param("amount", float, default=1.0, min=0.0, max=1.0,
                    description="0 keeps the mask, 1 inverts it fully"),),
      bypass={"mask": "mask"})
def invert(ctx, inputs, params):
    """Inverts a mask (1 − m), blended with the mask by an amount."""
    m, a = inputs["mask"], np.float32(params["amount"])
    return {"mask": (1.0 - a) * m + a * (1.0 - m)}
