"""Order-3 real spherical harmonics (9 coefficients), as SPEC section 1.

Index ``i = l*(l+1) + m`` for l = 0..2; world directions are unit vectors
``(x, y, z)`` in the Z-up world frame; Sloan's normalisation.  Lighting is
monochrome: a lighting is a float array of shape ``(9,)``; radiance from a
direction ω is ``L(ω) = Σ c[i] Y_i(ω)``.
"""
from __future__ import annotations

import numpy as np

SH_COUNT = 9
#: Band l of each coefficient index.
SH_BAND = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2])
#: Cosine-lobe convolution factors per band (irradiance / π of a Lambertian surface).
COSINE_LOBE = np.array([1.0, 2.0 / 3.0, 0.25])
#: ``d_i = ∫_{z>0} Y_i(ω) cosθ/π dω``: the unoccluded floor's diffuse denominator.
FLOOR_DENOMINATOR = np.array([0.282095, 0.0, 0.325735, 0.0, 0.0, 0.0, 0.157696, 0.0, 0.0])


def sh_basis(dirs: np.ndarray) -> np.ndarray:
    """Evaluate the 9 real SH basis functions.

    Parameters
    ----------
    dirs : (..., 3) float array
        Unit directions (x, y, z) in the world frame (Z up).  Not normalised
        here: pass unit vectors.

    Returns
    -------
    (..., 9) float array, same dtype as ``dirs`` (float64 for integer input).
    """
    d = np.asarray(dirs)
    if not np.issubdtype(d.dtype, np.floating):
        d = d.astype(np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = np.empty(d.shape[:-1] + (SH_COUNT,), dtype=d.dtype)
    out[..., 0] = 0.282095
    out[..., 1] = 0.488603 * y
    out[..., 2] = 0.488603 * z
    out[..., 3] = 0.488603 * x
    out[..., 4] = 1.092548 * x * y
    out[..., 5] = 1.092548 * y * z
    out[..., 6] = 0.315392 * (3.0 * z * z - 1.0)
    out[..., 7] = 1.092548 * x * z
    out[..., 8] = 0.546274 * (x * x - y * y)
    return out
