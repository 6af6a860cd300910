"""A cache for evaluations that run frame after frame (an object dragged over a photo).

Each frame of a drag makes new full-resolution outputs that no later frame
asks for again; :class:`FrameCache` keeps them for one frame only, so that
the next frame writes its outputs into the memory the last one freed
instead of into fresh pages (at 1280×720 the default graph's frame ran
38 ms this way against 45 ms, `neucomp bench pipeline`).
"""
from __future__ import annotations

from .evaluate import OutputCache


class FrameCache(OutputCache):
    """An :class:`~nodes.evaluate.OutputCache` with a one-frame tier for moving frames
    (the app's evaluation worker uses it; so does ``neucomp bench pipeline``).

    While the user drags, every frame produces new full-resolution outputs
    (about 45 MB at 1280×720) that no later frame will ask for again.  Kept
    in the LRU tier they would fill it for seconds, and every frame would
    write its outputs into fresh memory pages.  Between :meth:`begin` calls
    with ``transient=True`` new outputs go to a frame tier that the next
    such call drops, so a drag reuses one frame's worth of memory; outputs
    that did not change (the photo, the roughness features, the object) stay
    hits in the LRU tier.  ``begin(transient=False)`` (a full evaluation,
    e.g. when the drag ends) moves the last frame's outputs into the LRU tier.
    """

    def __init__(self, max_bytes: int = 2 << 30) -> None:
        super().__init__(max_bytes)
        self._frame: dict[str, dict] = {}
        self._transient = False

    def begin(self, transient: bool) -> None:
        """Start an evaluation; ``transient`` for the frames of a drag."""
        with self._lock:
            frame, self._frame, self._transient = self._frame, {}, bool(transient)
        if not transient:
            for key, outputs in frame.items():
                super().put(key, outputs)

    def get(self, key: str):
        hit = super().get(key)
        if hit is None:
            with self._lock:
                hit = self._frame.get(key)
        return hit

    def put(self, key: str, outputs) -> None:
        with self._lock:
            if self._transient:
                self._frame[key] = outputs
                return
        super().put(key, outputs)

    def clear(self) -> None:
        with self._lock:
            self._frame = {}
        super().clear()

    def __bool__(self) -> bool:
        # An empty cache has len() == 0; the worker's cache stays true so that
        # a ``cache or OutputCache()`` (as Evaluator once had) keeps sharing it.
        return True
