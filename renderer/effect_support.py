"""Where the object affects the floor: the support of its shadow and reflection (SPEC §2, *effects' support*).

The shadow and reflection networks refine the raw PRT layers (paper Eq. 14,
16); they have no reason to change the photo where those layers say the
object does nothing.  Measured against path tracing
(``tools/mitsuba_insertion.py``, docs/lighting.md) the reflection network
adds a broad glow around the object under a clear sky, on every floor, well
beyond the object's mirror image.  :func:`support_weight` turns a raw layer
into a weight in [0, 1] (1 where the layer is at least ``eps`` of its
scale, falling off linearly to 0 where it is 0, then grown by ``margin_px``
pixels of the network grid), and the network nodes multiply their output by
it (``confine``): outside the support the shadow is 0 and the reflection 0,
so the composite there is the photo exactly.

Everything runs on the network grid (about 128 × 171 for a 1280 × 720
photo): a few arithmetic passes and one small grey dilation.
"""
from __future__ import annotations

import numpy as np

#: Shadow support threshold: the raw diffuse shadow ``S_diff`` (the share of
#: the floor's light the object removes, Eq. 11) at which a network's shadow
#: counts in full.
SHADOW_EPS = 0.01
#: Reflection support threshold, relative to the peak of
#: ``max(|R_glossy − S_glossy∘B|, |R_spec − S_spec∘B|)`` over the frame.
REFLECTION_EPS = 0.01
#: Dilation of the support on the network grid, pixels (the networks'
#: receptive field blurs what they change by a few pixels).
MARGIN_PX = 2


def _magnitude(layer: np.ndarray) -> np.ndarray:
    """``max_c |layer|`` (h, w) float32 of an (h, w, C) or (h, w) layer (per plane: numpy's
    reductions over an innermost axis of 3 run as slow strided loops)."""
    import cv2
    a = np.asarray(layer, np.float32)
    if a.ndim == 2 or a.shape[2] == 1:
        return np.abs(a.reshape(a.shape[:2]))
    planes = cv2.split(np.ascontiguousarray(a))
    out = np.abs(planes[0])
    for p in planes[1:]:
        np.maximum(out, np.abs(p), out=out)
    return out


def _weight(a: np.ndarray, scale: float, margin_px: int) -> np.ndarray:
    import cv2
    if scale <= 0.0:
        return np.zeros(a.shape[:2] + (1,), np.float32)
    w = np.minimum(a * np.float32(1.0 / scale), np.float32(1.0))
    if margin_px > 0:
        k = 2 * int(margin_px) + 1
        w = cv2.dilate(w, np.ones((k, k), np.uint8))
    return np.ascontiguousarray(w.reshape(a.shape[:2] + (1,)), dtype=np.float32)


def support_weight(layer: np.ndarray, eps: float, margin_px: int = MARGIN_PX,
                   relative: bool = False) -> np.ndarray:
    """A soft support mask of a raw layer.

    Parameters
    ----------
    layer : (h, w, C) float32
        A raw layer on the network grid (``S_diff``, or the reflection
        network's inputs); its magnitude ``max_c |layer|`` is used.
    eps : float
        The magnitude at which the weight reaches 1 (absolute, or a share of
        the frame's peak magnitude when ``relative``).
    margin_px : int
        Grey dilation of the weight by a (2 m + 1)² square, network pixels.
    relative : bool
        Measure ``eps`` against the peak magnitude (a layer that is zero
        everywhere gives a zero weight).

    Returns
    -------
    (h, w, 1) float32
        ``clip(max_c |layer| / eps', 0, 1)`` dilated, in [0, 1]; exactly 0
        more than ``margin_px`` pixels from where the layer is non-zero.
    """
    a = _magnitude(layer)
    return _weight(a, float(eps) * (float(a.max()) if relative else 1.0), margin_px)


def shadow_support(shadow_inputs: np.ndarray, eps: float = SHADOW_EPS, margin_px: int = MARGIN_PX) -> np.ndarray:
    """Support weight (h, w, 1) float32 of the shadow from the shadow network's inputs.

    ``shadow_inputs`` (h, w, 9) float32 are ``c_i S_diff,n^i / Σ c·S_diff,d``
    (Eq. 14): their sum over i is the raw shadow ``S_diff`` (Eq. 11).
    """
    x = np.ascontiguousarray(shadow_inputs, dtype=np.float32)
    h, w, n = x.shape
    raw = (x.reshape(h * w, n) @ np.ones(n, np.float32)).reshape(h, w)      # BLAS, not a strided sum
    return _weight(np.maximum(raw, np.float32(0.0)), float(eps), margin_px)


def reflection_support(refl_glossy: np.ndarray, refl_spec: np.ndarray, eps: float = REFLECTION_EPS,
                       margin_px: int = MARGIN_PX) -> np.ndarray:
    """Support weight (h, w, 1) float32 of the reflection from the reflection network's inputs.

    ``refl_glossy``, ``refl_spec``: (h, w, 3) float32, ``R_glossy − S_glossy∘B``
    and ``R_spec − S_spec∘B`` on the network grid (Eq. 16; zero wherever
    the object's mirror image and its glossy blur do not reach).
    """
    a = np.maximum(_magnitude(refl_glossy), _magnitude(refl_spec))
    return _weight(a, float(eps) * float(a.max()), margin_px)
