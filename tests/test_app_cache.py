"""The evaluation worker's cache: an LRU tier and a one-frame tier for drags."""
from __future__ import annotations

import numpy as np

from nodes.frame_cache import FrameCache


def _out(mb: float) -> dict:
    return {"image": np.zeros(int(mb * (1 << 20)) // 4, np.float32)}


def test_drag_frames_replace_each_other_and_a_full_evaluation_keeps_the_last():
    c = FrameCache(max_bytes=100 << 20)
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
    c = FrameCache()
    c.begin(transient=False)
    c.put("a", _out(0.1))
    c.begin(transient=True)
    c.put("b", _out(0.1))
    c.clear()
    assert c.get("a") is None and c.get("b") is None
    assert bool(c)   # an empty cache is still the worker's cache


def test_a_proxy_frame_that_cannot_run_small_falls_back_to_full_resolution(tmp_path):
    """A constant layer of the photo's full size cannot blend with a proxy-sized
    photo: the worker answers that frame at full resolution instead of failing."""
    import nodes.library.builtin  # noqa: F401
    from app.evaluation import EvalRequest, EvalWorker
    from nodes.graph import Graph
    from renderer.image_io import write_image
    write_image(tmp_path / "photo.exr", np.full((24, 40, 3), 0.5, np.float32))
    g = Graph(base_dir=str(tmp_path))
    g.add_node("load_image", "photo", {"path": "photo.exr"})
    g.add_node("constant", "tint", {"value": [0.25], "width": 40, "height": 24})
    g.add_node("blend", "blend")
    g.connect("photo", "image", "blend", "background")
    g.connect("tint", "image", "blend", "reflection")
    worker = EvalWorker()
    small = worker._evaluate(EvalRequest(1, 1, g, ("blend", "composite"), full=False, proxy=2))
    assert small.error is None and small.proxy == 1 and small.value.shape == (24, 40, 3)
    np.testing.assert_allclose(small.value, 0.75)
    g.remove_node("tint")
    ok = worker._evaluate(EvalRequest(1, 2, g, ("blend", "composite"), full=False, proxy=2))
    assert ok.error is None and ok.proxy == 2 and ok.value.shape == (12, 20, 3)
