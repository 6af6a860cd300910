"""Colour management with OpenColorIO (issue 17 item 2): the photo's input colour
space to the working space, and display / view transforms for looking at it.

The working space is **linear Rec. 709 primaries, D65** (SPEC section 1: every
layer is linear light), the colour space ``Linear Rec.709 (sRGB)`` of OCIO's
built-in studio config, pinned to :data:`CONFIG_URI` so that a graph gives the
same numbers with a later OpenColorIO.  An input colour space names what the
file's numbers mean: for 8/16-bit files the encoded values (0..1), for float
files (EXR, HDR, float TIFF) the values as stored.  ``auto`` keeps the
project's own rule (8/16-bit files are sRGB-encoded Rec. 709, float files are
already linear Rec. 709), without OpenColorIO.

OpenColorIO is imported on first use only; processors are cached per space and
built lossless (no fast pow/log approximations).
"""
from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np

from .errors import InputError

#: OCIO's built-in studio config, this exact version.
CONFIG_URI = "ocio://studio-config-v5.0.0_aces-v2.1_ocio-v2.6"
#: The working space (linear light, Rec. 709 primaries, D65).
WORKING_SPACE = "Linear Rec.709 (sRGB)"
#: ``auto``: 8/16-bit files sRGB-decoded, float files taken as linear Rec. 709 (no OCIO).
AUTO = "auto"
#: Input spaces offered first (the rest of the config's scene-referred spaces follow).
COMMON_INPUTS = ("sRGB Encoded Rec.709 (sRGB)", "Linear Rec.709 (sRGB)", "Camera Rec.709",
                 "Gamma 2.4 Encoded Rec.709", "ACEScg", "ACES2065-1", "ACEScct", "Linear P3-D65",
                 "sRGB Encoded P3-D65", "Linear Rec.2020", "ARRI LogC3 (EI800)", "ARRI LogC4",
                 "S-Log3 S-Gamut3", "S-Log3 S-Gamut3.Cine", "V-Log V-Gamut", "Log3G10 REDWideGamutRGB",
                 "CanonLog3 CinemaGamut D55", "BMDFilm WideGamut Gen5", "Apple Log")
_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def config():
    """The pinned OCIO config (``PyOpenColorIO.Config``)."""
    try:
        import PyOpenColorIO as ocio
    except ImportError as exc:                      # pragma: no cover - a dependency of the project
        raise InputError("colour management needs OpenColorIO (pip install opencolorio)") from exc
    return ocio.Config.CreateFromFile(CONFIG_URI)


def input_spaces() -> tuple[str, ...]:
    """``auto``, then :data:`COMMON_INPUTS`, then the config's other colour spaces
    (displays excluded: those are outputs)."""
    names = [cs.getName() for cs in config().getColorSpaces()]
    rest = [n for n in names if n not in COMMON_INPUTS and not n.endswith(" - Display")]
    return (AUTO,) + tuple(n for n in COMMON_INPUTS if n in names) + tuple(rest)


def displays() -> tuple[str, ...]:
    """The config's displays (``sRGB - Display``, ``Rec.1886 Rec.709 - Display``, …)."""
    return tuple(config().getDisplays())


def views(display: str) -> tuple[str, ...]:
    """The views of a display (``ACES 2.0 - SDR 100 nits (Rec.709)``, ``Un-tone-mapped``, …)."""
    _check_display(display)
    return tuple(config().getViews(display))


def _check_space(space: str) -> None:
    if config().getColorSpace(space) is None:
        raise InputError(f"colour space {space!r} is not in OpenColorIO's studio config "
                         f"(for example: {', '.join(COMMON_INPUTS[:4])})")


def _check_display(display: str) -> None:
    if display not in config().getDisplays():
        raise InputError(f"display {display!r} is not in OpenColorIO's studio config "
                         f"(choose from {', '.join(config().getDisplays())})")


@lru_cache(maxsize=64)
def _cpu(src: str, dst: str | None = None, display: str | None = None, view: str | None = None):
    import PyOpenColorIO as ocio
    cfg = config()
    if display is None:
        proc = cfg.getProcessor(src, dst)
    else:
        t = ocio.DisplayViewTransform(src=src, display=display, view=view)
        proc = cfg.getProcessor(t)
    # Lossless: OCIO's default CPU optimisation approximates pow/log/exp (2.4e-5 off the
    # sRGB curve at 1.0); working-space numbers are data here, not only pixels to look at.
    return proc.getOptimizedCPUProcessor(ocio.OPTIMIZATION_LOSSLESS)


def _apply(cpu, rgb: np.ndarray) -> np.ndarray:
    out = np.ascontiguousarray(rgb, dtype=np.float32).copy()
    with _LOCK:
        cpu.applyRGB(out)
    return out


def to_working(rgb: np.ndarray, space: str) -> np.ndarray:
    """Values in ``space`` to the working space.

    Parameters
    ----------
    rgb : (H, W, 3) float
        The file's values: encoded 0..1 for 8/16-bit files, as stored for float files.
    space : str
        An OCIO colour space of the studio config (:func:`input_spaces`, not ``auto``).

    Returns
    -------
    (H, W, 3) float32, linear Rec. 709 (D65), a new array.
    """
    _check_space(space)
    if space == WORKING_SPACE:
        return np.array(rgb, dtype=np.float32, copy=True)
    return _apply(_cpu(space, WORKING_SPACE), rgb)


def to_display(rgb: np.ndarray, display: str = "sRGB - Display", view: str = "Un-tone-mapped", *,
               exposure_stops: float = 0.0, gamma: float = 1.0) -> np.ndarray:
    """Working-space values to a display's encoded values through one of its views.

    Parameters
    ----------
    rgb : (H, W, 3) float
        Linear Rec. 709.
    display, view : str
        Of the studio config (:func:`displays`, :func:`views`).
    exposure_stops : float
        Scene-linear gain ``2**exposure_stops`` before the view.
    gamma : float
        Display gamma after it, ``out ** (1 / gamma)`` (1: none).

    Returns
    -------
    (H, W, 3) float32 display-encoded values (0..1 for SDR displays).
    """
    _check_display(display)
    if view not in config().getViews(display):
        raise InputError(f"view {view!r} is not a view of {display!r} (choose from "
                         f"{', '.join(config().getViews(display))})")
    x = np.asarray(rgb, np.float32)
    if exposure_stops:
        x = x * np.float32(2.0 ** float(exposure_stops))
    out = _apply(_cpu(WORKING_SPACE, None, display, view), x)
    if gamma != 1.0:
        if not gamma > 0.0:
            raise InputError(f"display gamma {gamma!r} must be > 0")
        out = np.power(np.maximum(out, 0.0), np.float32(1.0 / gamma))
    return out
