"""The sRGB transfer curves of IEC 61966-2-1 (photos are decoded from sRGB to
linear light on load and encoded back only for 8/16-bit files and display)."""
from __future__ import annotations

import numpy as np

#: Encoded value where the linear segment of the decoding curve ends.
SRGB_DECODE_THRESHOLD = np.float32(0.04045)
#: Linear value where the linear segment of the encoding curve ends.
SRGB_ENCODE_THRESHOLD = np.float32(0.0031308)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """Decode sRGB-encoded values to linear light (IEC 61966-2-1).

    ``x / 12.92`` for ``x <= 0.04045``, else ``((x + 0.055) / 1.055) ** 2.4``.

    Parameters
    ----------
    x : array_like, any shape
        Encoded values, nominally in [0, 1].  Negative values give 0; values
        above 1 follow the power segment (no clipping).

    Returns
    -------
    np.ndarray, float32, same shape as ``x``
        Linear-light values.
    """
    x = np.maximum(np.asarray(x, dtype=np.float32), np.float32(0.0))
    power = ((x + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4)
    return np.where(x <= SRGB_DECODE_THRESHOLD, x / np.float32(12.92), power).astype(np.float32, copy=False)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Encode linear-light values with the sRGB curve (IEC 61966-2-1).

    ``12.92 x`` for ``x <= 0.0031308``, else ``1.055 x ** (1 / 2.4) - 0.055``.

    Parameters
    ----------
    x : array_like, any shape
        Linear-light values.  Negative values (and NaN) give 0: the curve is
        not defined for them and a negative light level cannot be displayed.
        Values above 1 follow the power segment (no clipping); clip the
        result if it is to be quantised.

    Returns
    -------
    np.ndarray, float32, same shape as ``x``
        sRGB-encoded values.
    """
    x = np.asarray(x, dtype=np.float32)
    x = np.where(x > 0, x, np.float32(0.0))  # also maps NaN to 0
    power = np.float32(1.055) * x ** np.float32(1.0 / 2.4) - np.float32(0.055)
    return np.where(x <= SRGB_ENCODE_THRESHOLD, x * np.float32(12.92), power).astype(np.float32, copy=False)
