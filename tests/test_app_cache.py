"""The evaluation worker's cache: an LRU tier and a one-frame tier for drags."""
from __future__ import annotations

import numpy as np

from app.evaluation import SharedCache


def _out(mb: float) -> dict:
    return {"image": np.zeros(int(mb * (1 << 20)) // 4, np.float32)}


def test_drag_frames_replace_each_other_and_a_full_evaluation_keeps_the_last():
    c = SharedCache(max_bytes=100 << 20)
    c.begin(transient=False)
    c.put("photo", _out(1))
    for frame in range(5):
        c.begin(transient=True)
        assert c.get("photo") is not None                 # unchanged nodes stay hits
        assert c.get(f"render@{frame - 1}") is None       # the previous frame is gone
        c.put(f"render@{frame}", _out(10))
        assert c.get(f"render@{frame}") is not None       # reused within its frame
    assert len(c) == 1                                    # the LRU tier holds only the photo
    c.begin(transient=False)                              # the drag ended
    assert c.get("render@4") is not None and len(c) == 2  # the last frame was kept
    c.put("blend", _out(1))
    c.begin(transient=True)
    assert c.get("render@4") is not None and c.get("blend") is not None


def test_clear_empties_both_tiers():
    c = SharedCache()
    c.begin(transient=False)
    c.put("a", _out(0.1))
    c.begin(transient=True)
    c.put("b", _out(0.1))
    c.clear()
    assert c.get("a") is None and c.get("b") is None
    assert bool(c)   # an empty cache is still the worker's cache
