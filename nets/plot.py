"""The loss-curve picture of a training run, drawn with OpenCV (no plotting
library): one panel, stages side by side on the step axis, log-scaled loss,
training loss as thin lines and validation loss as thick lines with dots."""
from __future__ import annotations

import math
import os
from typing import Iterable, Mapping

import numpy as np

from renderer.atomic import atomic_write_bytes
from renderer.errors import InputError

_COLOURS = {  # BGR
    "light": (200, 120, 30), "shadow": (40, 40, 200), "reflection": (40, 160, 40),
    "mask": (160, 60, 160), "e2e": (20, 140, 230),
}
_SIZE = (960, 540)
_MARGIN = (70, 30, 30, 50)  # left, top, right, bottom


def draw_loss_curves(rows: Iterable[Mapping[str, str]], size: tuple[int, int] = _SIZE) -> np.ndarray:
    """Render the curves of a run's log rows.

    Parameters
    ----------
    rows : iterable of mappings
        Log rows with ``stage``, ``step`` and ``train_loss`` and/or
        ``val_loss`` (strings or numbers; empty means absent).
    size : (width, height) in pixels.

    Returns
    -------
    (height, width, 3) uint8 BGR image.
    """
    import cv2
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    segments: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for r in rows:
        stage = str(r.get("stage", ""))
        seg = segments.setdefault(stage, {"train": [], "val": []})
        step = float(r.get("step", 0) or 0)
        for kind in ("train", "val"):
            v = r.get(f"{kind}_loss", "")
            if v not in ("", None):
                v = float(v)
                if math.isfinite(v) and v > 0:
                    seg[kind].append((step, v))
    values = [v for s in segments.values() for k in s.values() for _, v in k]
    left, top, right, bottom = _MARGIN
    pw, ph = w - left - right, h - top - bottom
    cv2.rectangle(img, (left, top), (left + pw, top + ph), (0, 0, 0), 1)
    if not values:
        cv2.putText(img, "no losses logged yet", (left + 20, top + 40), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 1)
        return img
    lo, hi = math.log10(min(values)), math.log10(max(values))
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    spans, offset = [], 0.0
    for stage, seg in segments.items():
        steps = [s for k in seg.values() for s, _ in k]
        length = max(steps) if steps else 1.0
        spans.append((stage, offset, max(length, 1.0)))
        offset += max(length, 1.0)
    total = offset

    def px(x: float, v: float) -> tuple[int, int]:
        return (int(left + pw * x / total), int(top + ph * (1.0 - (math.log10(v) - lo) / (hi - lo))))

    for decade in range(math.floor(lo), math.ceil(hi) + 1):
        for m in (1, 2, 5):
            v = m * 10.0 ** decade
            if lo <= math.log10(v) <= hi:
                _, y = px(0.0, v)
                cv2.line(img, (left, y), (left + pw, y), (225, 225, 225), 1)
                cv2.putText(img, f"{v:g}", (4, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (80, 80, 80), 1)
    for stage, start, _length in spans:
        colour = _COLOURS.get(stage, (90, 90, 90))
        x0, _ = px(start, 10 ** hi)
        cv2.line(img, (x0, top), (x0, top + ph), (180, 180, 180), 1)
        cv2.putText(img, stage, (x0 + 4, top + ph + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1)
        seg = segments[stage]
        for kind, thick in (("train", 1), ("val", 2)):
            pts = [px(start + s, v) for s, v in sorted(seg[kind])]
            if len(pts) > 1:
                cv2.polylines(img, [np.asarray(pts, np.int32)], False, colour, thick, cv2.LINE_AA)
            if kind == "val":
                for p in pts:
                    cv2.circle(img, p, 3, colour, -1, cv2.LINE_AA)
    cv2.putText(img, "loss (log scale): thin = training, thick = validation; x = step within each stage",
                (left, top - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    return img


def write_loss_curves(path: str | os.PathLike, rows: Iterable[Mapping[str, str]]) -> None:
    """Draw :func:`draw_loss_curves` and write it as a PNG, atomically."""
    import cv2
    ok, data = cv2.imencode(".png", draw_loss_curves(rows))
    if not ok:
        raise InputError(f"could not encode the loss curve for {path}")
    atomic_write_bytes(path, data.tobytes())
