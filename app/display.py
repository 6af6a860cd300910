"""Turning port values into 8-bit pictures for the viewer and the layer
inspector (no Qt here: plain numpy, so the worker thread can make thumbnails).

Values follow SPEC section 1: float32 linear light, ``(H, W, C)``, row 0 at
the top.  What a picture shows is chosen by a *channel* string:

``"RGB"``   the first three channels (one channel is shown grey)
``"R" "G" "B"``  one colour channel, grey
``"L"``     Rec. 709 luminance
``"A"``     alpha, grey: the fourth channel of an RGBA layer, the only
            channel of a one-channel mask (A, S); ``"c3"`` still works
``"c<k>"``  channel ``k`` (features and masks), grey

Exposure is in stops (the value is multiplied by ``2**exposure`` before
display).  The normal mode encodes to sRGB; the false-colour mode is for
signed layers (differences, SH basis slices, features): negative values
blue, positive orange, zero black, scaled so that the 99.5th percentile of
``|v|`` (times the exposure) reaches full brightness.
"""
from __future__ import annotations

import dataclasses
import math
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from renderer.numba_cache import compiled_at_first_call

_REC709 = np.array([0.2126, 0.7152, 0.0722], np.float32)


def _sqrt_srgb_lut() -> np.ndarray:
    k = np.arange(256, dtype=np.float64) / 255.0
    x = k * k
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.clip(np.rint(s * 255.0), 0, 255).astype(np.uint8)


#: sRGB 8-bit of the linear value (k/255)**2, k = 0..255
SQRT_SRGB_LUT = _sqrt_srgb_lut()


def is_sh(value: Any) -> bool:
    """Whether a port value is SH lighting: monochrome ``(9,)`` or RGB ``(9, 3)``
    float64 (layers are float32, SPEC section 1)."""
    return isinstance(value, np.ndarray) and (value.shape == (9,) or (value.shape == (9, 3)
                                                                        and value.dtype == np.float64))


def layer_array(value: Any, layer: str | None = None) -> np.ndarray | None:
    """The ``(H, W, C)`` float array a port value shows, or None.

    Arrays are returned as they are; a layer stack (a dict of arrays) gives
    ``layer`` when named and present, else its ``composite``, ``I`` or ``B``
    layer, else the first layer by name.  SH lighting (:func:`is_sh`) is no
    layer: None.
    """
    if is_sh(value) and value.ndim == 2:
        return None
    if isinstance(value, np.ndarray) and value.ndim == 3:
        return value
    if isinstance(value, np.ndarray) and value.ndim == 2:
        return value[..., None]
    if isinstance(value, dict):
        arrays = {k: v for k, v in value.items() if isinstance(v, np.ndarray) and v.ndim in (2, 3)}
        if not arrays:
            return None
        for name in (layer, "composite", "I", "B"):
            if name is not None and name in arrays:
                return layer_array(arrays[name])
        return layer_array(arrays[sorted(arrays)[0]])
    return None


def stack_layers(value: Any) -> list[str]:
    """Names of the array layers of a stack value (sorted), [] for others."""
    if isinstance(value, dict):
        return sorted(k for k, v in value.items() if isinstance(v, np.ndarray) and v.ndim in (2, 3))
    return []


def channel_choices(array: np.ndarray) -> list[str]:
    """The channel strings that make sense for an ``(H, W, C)`` array."""
    c = array.shape[2]
    if c == 1:
        return ["c0", "A"]
    if c == 3:
        return ["RGB", "R", "G", "B", "L"]
    if c == 4:
        return ["RGB", "R", "G", "B", "A", "L"]
    return ["RGB"] + [f"c{k}" for k in range(c)]


def select_channels(array: np.ndarray, channel: str = "RGB") -> np.ndarray:
    """``(H, W, 3)`` or ``(H, W, 1)`` float32 view of what ``channel`` shows.

    Raises
    ------
    ValueError
        For an unknown channel string or a channel the array does not have.
    """
    c = array.shape[2]
    if channel == "RGB":
        return array[..., :3] if c >= 3 else array[..., :1]
    if channel in ("R", "G", "B"):
        k = "RGB".index(channel)
        if k >= c:
            raise ValueError(f"channel {channel} of a {c}-channel layer")
        return array[..., k:k + 1]
    if channel == "L":
        if c < 3:
            return array[..., :1]
        return (array[..., :3] @ _REC709)[..., None]
    if channel == "A":
        if c not in (1, 4):
            raise ValueError(f"no alpha in a {c}-channel layer")
        return array[..., c - 1:c]
    if channel.startswith("c") and channel[1:].isdigit():
        k = int(channel[1:])
        if k >= c:
            raise ValueError(f"channel {k} of a {c}-channel layer")
        return array[..., k:k + 1]
    raise ValueError(f"unknown channel {channel!r}")


def pick_channel(current: str, choices: list[str]) -> str:
    """``current`` if it is one of ``choices``, else what it is called there
    (``"c3"`` of an RGBA layer is ``"A"``), else the first choice."""
    if current in choices:
        return current
    if current == "c3" and "A" in choices:
        return "A"
    return choices[0]


#: The viewer's default display and view: sRGB, no tone mapping (the fast path below).
DEFAULT_DISPLAY, DEFAULT_VIEW = "sRGB - Display", "Un-tone-mapped"


def to_rgb8(array: np.ndarray, *, channel: str = "RGB", exposure: float = 0.0,
            false_colour: bool = False, display: str = DEFAULT_DISPLAY, view: str = DEFAULT_VIEW,
            gamma: float = 1.0) -> np.ndarray:
    """An 8-bit RGB picture of a layer.

    Parameters
    ----------
    array : (H, W, C) float
        Linear values (any sign; NaN shows black).
    channel : str
        What to show (module docstring).
    exposure : float
        Stops: the value is multiplied by ``2**exposure``.
    false_colour : bool
        Diverging colours for signed data instead of sRGB encoding.
    display, view : str
        OpenColorIO display and view of the studio config
        (:mod:`renderer.colour_management`): sRGB, Rec.1886, Display P3, …;
        ``Un-tone-mapped``, the ACES 2.0 views, …  The default pair is the
        plain sRGB encoding, done here without OpenColorIO (within one level).
    gamma : float
        Display gamma after the view (``out ** (1/gamma)``; 1: none).

    Returns
    -------
    (H, W, 3) uint8, C-contiguous, display-encoded (or false colour).
    """
    sel = select_channels(array, channel)
    gain = float(2.0 ** exposure)
    if false_colour:
        return _false_colour(sel[..., 0] if sel.shape[2] == 1 else sel[..., :3] @ _REC709, gain)
    if (display, view, gamma) != (DEFAULT_DISPLAY, DEFAULT_VIEW, 1.0):
        from renderer.colour_management import to_display
        rgb = np.repeat(sel, 3, axis=2) if sel.shape[2] == 1 else np.ascontiguousarray(sel[..., :3])
        rgb = np.nan_to_num(rgb.astype(np.float32), nan=0.0, posinf=3e38, neginf=0.0)
        out = to_display(rgb, display, view, exposure_stops=exposure, gamma=gamma)
        return np.ascontiguousarray(np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8))
    out = encode_srgb8(sel, gain)
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return np.ascontiguousarray(out)


#: :class:`FrameEncoder` converts only the changed box of frames of at least this many pixels
#: (1080p, not a half-size proxy frame) ...
INCREMENTAL_MIN_PIXELS = 1_000_000
#: ... when that box is at most this share of the frame.
INCREMENTAL_MAX_SHARE = 0.5


class FrameEncoder:
    """:func:`to_rgb8` for frame after frame of a drag: a composite of the same photo as the last
    one is encoded again only where either of them differs from the photo.

    The Blend records where its composite can differ from the photo
    (:func:`renderer.layer_support.mark_photo_box`); outside both frames' boxes
    the two composites are the photo's own pixels, and the encoding is per
    pixel, so the last picture's pixels are this one's there.  False colour is
    scaled by the whole frame, and an unmarked array has no such box: those are
    encoded whole, and so is a frame under :data:`INCREMENTAL_MIN_PIXELS` or one
    whose changed box is over :data:`INCREMENTAL_MAX_SHARE` of it (copying the
    last picture would cost more than it saves).  The pictures returned are
    never written afterwards.
    """

    def __init__(self) -> None:
        self._last: LastPicture | None = None

    def encode(self, array: np.ndarray, **settings) -> np.ndarray:
        """``to_rgb8(array, **settings)``: (H, W, 3) uint8, C-contiguous, a new array."""
        from renderer.layer_support import EMPTY, known_photo_box, union
        mark = known_photo_box(array)
        last, self._last = self._last, None
        if mark is None or settings.get("false_colour"):
            return to_rgb8(array, **settings)
        photo, box = mark
        h, w = array.shape[:2]
        if (last is not None and last.photo() is photo and last.key == settings
                and last.picture.shape[:2] == (h, w) and h * w >= INCREMENTAL_MIN_PIXELS):
            y0, y1, x0, x1 = changed = union([box, last.box])
            if (y1 - y0) * (x1 - x0) <= INCREMENTAL_MAX_SHARE * h * w:
                out = last.picture.copy()
                if changed != EMPTY:
                    out[y0:y1, x0:x1] = to_rgb8(array[y0:y1, x0:x1], **settings)
                self._last = LastPicture(weakref.ref(photo), box, dict(settings), out)
                return out
        out = to_rgb8(array, **settings)    # a small frame, or most of it changed: a copy would cost more
        self._last = LastPicture(weakref.ref(photo), box, dict(settings), out)
        return out


@dataclasses.dataclass(frozen=True)
class LastPicture:
    """The last picture of :class:`FrameEncoder` (or :class:`app.display_reduce.ReducedFrames`): of
    a composite of ``photo`` that differs from it in ``box`` (y0, y1, x0, x1), made with ``key``
    (the display settings, and the sizes where they matter)."""

    photo: weakref.ref
    box: tuple[int, int, int, int]
    key: Any
    picture: np.ndarray


def shrink_picture(array: np.ndarray, width: int, height: int) -> np.ndarray:
    """An 8-bit (or float32) picture scaled to the size the viewer shows it, in its own dtype.

    An area average at a non-integer ratio costs 8 ms for a 1920 × 1080 8-bit picture
    here; the integer reduction and the bilinear step together about 1 ms.  Shown
    larger or at more than half size, it is the bilinear step alone.

    Parameters
    ----------
    array : (H, W, C) float32 or uint8
    width, height : int
        The size it is shown at, pixels (>= 1).

    Returns
    -------
    (height, width, C), ``array``'s dtype, C-contiguous.
    """
    import cv2
    h, w = array.shape[:2]
    a = np.ascontiguousarray(array)
    k = max(1, min(w // int(width), h // int(height)))
    if k > 1:
        a = cv2.resize(a, (w // k, h // k), interpolation=cv2.INTER_AREA)
    out = cv2.resize(a, (int(width), int(height)), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(out.reshape(int(height), int(width), array.shape[2]))


def encode_srgb8(x: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """``x * gain`` (linear, any shape, float) as 8-bit sRGB for display.

    The value is clipped to [0, 1] (NaN shows black), its square root is
    quantised to 8 bits and a 256-entry table maps that code to sRGB: the
    square root spaces codes much as sRGB does, so the result is within one
    level of the exact encoding (the tests check a fine ramp).  One compiled
    pass without the GIL (:func:`_srgb_codes`: the clip, with the gain folded
    in as a clip at ``1/gain`` and a scale of ``255·√gain``, the square root
    and the rounding) and OpenCV's table lookup.  This runs on the GUI thread
    for every frame of a drag, beside the evaluation: the one pass took the
    encoding of a 1240 × 698 picture from 4.2–5.2 ms (four OpenCV passes, the
    same codes) to 1.7–2.4 ms.
    """
    import cv2
    flat = np.ascontiguousarray(x, dtype=np.float32).reshape(-1)
    g = max(float(gain), 1e-30)
    code = np.empty(flat.shape, np.uint8)
    _srgb_codes(flat, np.float32(min(1.0 / g, 3e38)), np.float32(255.0 * math.sqrt(g)), code)
    return cv2.LUT(code.reshape(x.shape[0], -1), SQRT_SRGB_LUT).reshape(x.shape)


@compiled_at_first_call
def _srgb_codes(flat, top, scale, code):  # pragma: no cover - compiled
    """``code[i] = round(√clip(flat[i], 0, top) · scale)`` (half to even, as OpenCV rounds), NaN to 0:
    the square-root code of :func:`encode_srgb8`.  ``flat`` (N,) float32, ``code`` (N,) uint8."""
    zero = np.float32(0.0)
    for i in range(flat.shape[0]):
        v = flat[i]
        v = v if v > zero else zero          # NaN and negatives to 0
        v = v if v < top else top            # +inf to the top
        code[i] = np.uint8(np.int32(np.rint(np.sqrt(v) * scale)))


def _false_colour(v: np.ndarray, gain: float) -> np.ndarray:
    v = np.nan_to_num(v.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    a = np.abs(v)
    scale = float(np.percentile(a, 99.5)) if a.size else 0.0
    if scale <= 0.0:
        scale = float(a.max()) if a.size else 0.0
    # divide first: gain / scale overflows float32 for a subnormal scale, and inf * 0 is NaN
    with np.errstate(over="ignore"):
        t = np.clip(v / np.float32(scale) * np.float32(gain), -1.0, 1.0) if scale > 0 else np.zeros_like(v)
    pos, neg = np.clip(t, 0, 1), np.clip(-t, 0, 1)
    # orange (1, 0.55, 0.1) for positive, blue (0.15, 0.45, 1) for negative, in display space
    r = pos * 1.0 + neg * 0.15
    g = pos * 0.55 + neg * 0.45
    b = pos * 0.10 + neg * 1.0
    out = np.stack([r, g, b], axis=-1)
    return np.ascontiguousarray(np.rint(np.sqrt(out) * 255.0).astype(np.uint8))


def thumbnail(array: np.ndarray, max_side: int = 112) -> np.ndarray:
    """A small sRGB picture of a layer: ``(h, w, 3)`` uint8 with the longer
    side at most ``max_side``, area-averaged in linear light; 1-channel
    layers grey, layers of other channel counts show their first three (or
    first) channels, signed layers (any value below 0) in false colour."""
    import cv2
    c = array.shape[2]
    many = c not in (1, 3, 4)
    a = np.ascontiguousarray(array[..., :3] if c >= 3 else array[..., :1], dtype=np.float32)
    h, w = a.shape[:2]
    s = min(1.0, max_side / max(h, w))
    if s < 1.0:
        # reduced first, then cleaned: NaN and inf are replaced in the thumbnail's pixels, not
        # in every pixel of the layer (25 ms a 1080p layer, ten of them each full evaluation)
        size = (max(1, round(w * s)), max(1, round(h * s)))
        a = cv2.resize(a, size, interpolation=cv2.INTER_AREA)
        if a.ndim == 2:
            a = a[..., None]
    elif h == 1 and w == 1:  # a constant: show a flat tile
        a = np.broadcast_to(a, (max_side // 2, max_side // 2, a.shape[2])).copy()
    a = np.nan_to_num(a)
    signed = many or bool((a < 0).any())
    return to_rgb8(a, channel="RGB" if a.shape[2] == 3 else "c0", false_colour=signed)


def _sh_coefficients(coefficients) -> np.ndarray:
    """(9,) or (9, 3) float64 from a monochrome or RGB SH lighting (9, 27 or (9, 3) numbers)."""
    c = np.asarray(coefficients, dtype=np.float64)
    return c.reshape(9, 3) if c.size == 27 else c.reshape(9)


def sh_probe(coefficients, size: int = 96) -> np.ndarray:
    """A diffuse white sphere lit by SH lighting, seen from the photo's
    camera side (looking along +Y, Z up): ``(size, size, 3)`` uint8, sRGB.

    Parameters
    ----------
    coefficients : (9,) or (9, 3) float
        Monochrome lighting (a grey sphere) or RGB lighting (row i =
        l(l+1)+m, columns R, G, B: a coloured sphere), world frame.
    size : int
        Side of the picture, px.

    The irradiance is normalised by its maximum over the sphere (over the
    three channels for RGB, so the hue stays), so the picture shows the
    direction and colour of the light, not its strength.
    """
    from renderer.sh import eval_irradiance
    c = _sh_coefficients(coefficients)
    u = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, z = np.meshgrid(u, -u)
    r2 = x * x + z * z
    inside = r2 < 1.0
    y = -np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    normals = np.stack([x, y, z], axis=-1)
    if c.ndim == 2:
        e = eval_irradiance(c, normals.reshape(-1, 3)).reshape(size, size, 3)
        peak = float(e[inside].max()) if inside.any() else 0.0
        v = np.where(inside[..., None], e / peak if peak > 0 else 0.0, 0.0).astype(np.float32)
        rgb = to_rgb8(np.clip(v, 0.0, 1.0), channel="RGB")
        rgb[~inside] = (38, 38, 38)
        return rgb
    e = eval_irradiance(c, normals.reshape(-1, 3)).reshape(size, size)
    peak = float(e[inside].max()) if inside.any() else 0.0
    v = np.where(inside, e / peak if peak > 0 else 0.0, 0.0).astype(np.float32)
    rgb = to_rgb8(np.clip(v, 0.0, 1.0)[..., None], channel="c0")
    rgb[~inside] = (38, 38, 38)
    return rgb


def sh_latlong(coefficients, height: int = 48) -> np.ndarray:
    """The radiance of SH lighting as a lat-long panorama (``(height,
    2·height, 3)`` uint8, renderer.sh's equirect convention: row 0 the
    zenith, the centre column +X).

    Monochrome (9,) coefficients: grey, normalised by the maximum |radiance|;
    negative radiance (an unwindowed lighting) shows in false colour (blue
    below zero, orange above).  RGB (9, 3) coefficients: sRGB colour,
    normalised by the maximum over the three channels; directions where a
    channel is negative show false colour's blue, as bright as the most
    negative channel."""
    from renderer.sh import eval_radiance, equirect_directions
    c = _sh_coefficients(coefficients)
    dirs = equirect_directions(height, 2 * height).reshape(-1, 3)
    if c.ndim == 2:
        r = eval_radiance(c, dirs).reshape(height, 2 * height, 3)
        peak = float(np.abs(r).max())
        v = (r / peak if peak > 0 else r).astype(np.float32)
        out = to_rgb8(np.clip(v, 0.0, 1.0), channel="RGB")
        low = v.min(axis=-1)
        neg = low < 0
        if neg.any():
            t = np.sqrt(np.clip(-low[neg], 0.0, 1.0))[:, None]
            out[neg] = np.rint(t * np.sqrt(np.array([0.15, 0.45, 1.0])) * 255.0).astype(np.uint8)
        return out
    r = eval_radiance(c, dirs).reshape(height, 2 * height)
    peak = float(np.abs(r).max())
    v = (r / peak if peak > 0 else r).astype(np.float32)[..., None]
    return to_rgb8(v, channel="c0", false_colour=bool((v < 0).any()))


def sh_preview(coefficients, size: int = 96) -> np.ndarray:
    """:func:`sh_probe` beside :func:`sh_latlong` of the same lighting,
    monochrome (9,) or RGB (9, 3): ``(size, 3·size, 3)`` uint8 (the panorama
    is size × 2·size)."""
    sphere = sh_probe(coefficients, size)
    pano = sh_latlong(coefficients, size)
    return np.concatenate([sphere, pano], axis=1)


def describe(value: Any) -> str:
    """One line saying what a port value is (for tooltips and text tiles)."""
    if isinstance(value, np.ndarray):
        if value.ndim == 3:
            lo, hi = (float(np.nanmin(value)), float(np.nanmax(value))) if value.size else (0.0, 0.0)
            return f"{value.shape[1]}×{value.shape[0]}, {value.shape[2]} ch, {value.dtype}, range [{lo:.4g}, {hi:.4g}]"
        if value.shape == (9,):
            return "SH lighting: " + ", ".join(f"{v:.3g}" for v in value)
        if is_sh(value):
            from renderer.sh import luminance
            r, g, b = value[0]
            return (f"RGB SH lighting, c0 (R, G, B) = ({r:.3g}, {g:.3g}, {b:.3g}); luminance: "
                    + ", ".join(f"{v:.3g}" for v in luminance(value)))
        return f"array {value.shape} {value.dtype}"
    if isinstance(value, dict):
        names = stack_layers(value)
        return f"layer stack, {len(names)} layers: " + ", ".join(names[:12]) + (" …" if len(names) > 12 else "")
    if value is None:
        return "nothing"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        parts = []
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if isinstance(v, np.ndarray):
                parts.append(f"{f.name} {v.shape[0]}" if v.ndim else f"{f.name} {float(v):.4g}")
            elif isinstance(v, bool) or isinstance(v, int):
                parts.append(f"{f.name} {v}")
            elif isinstance(v, float):
                parts.append(f"{f.name} {v:.4g}")
            elif isinstance(v, str) and v:
                parts.append(f"{f.name} {Path(v).name if '/' in v else v}"[:40])
        return f"{type(value).__name__}: " + ", ".join(parts[:6])
    text = repr(value)
    return text if len(text) < 160 else text[:157] + "…"


def thumbnail_for(value: Any, max_side: int = 112) -> np.ndarray | None:
    """Thumbnail of any port value that has a picture (arrays, stacks, SH
    lighting, monochrome or RGB); None for the others (camera, object, ...)."""
    if is_sh(value):
        return sh_preview(value, max(16, max_side // 3))
    a = layer_array(value)
    if a is None or a.size == 0:
        return None
    return thumbnail(a, max_side)

