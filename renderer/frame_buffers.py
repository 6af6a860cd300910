"""Full-frame buffers handed out again once nothing holds them: a drag's frames write
over the last frames' memory and clear only what those frames wrote.

At 1920×1080 a frame of the default graph makes five full-size layers that are
zero, or the photo, almost everywhere: the colour and alpha outside the
object's rectangle, the confined shadow and reflection outside their support,
the composite outside the union of those (:mod:`renderer.layer_support`).
Made fresh, each costs a fill of the whole frame (``np.zeros``: 25 MB for three
channels, about 3 ms on one core) although the frame's work is in a box of
about 15 % of it.  :data:`FRAMES` keeps a few buffers of each frame size.  When
one is asked for and a buffer of that shape is held by nobody else (its
reference count is the pool's own), it is returned after clearing only where
it can differ from what is asked:

- :meth:`FrameBuffers.zeros`: the support box its last user recorded with
  :func:`~renderer.layer_support.mark_support` (the whole frame if none), less
  the box its caller says it writes next (``filled``);
- :meth:`FrameBuffers.photo_outside`: the box its last user was given, less the
  caller's, when it held the same photo array (graph values are never modified
  in place, so the same array object has the same pixels).

Of several free buffers of a shape, a ``filled`` caller gets the one that suits
its box (:func:`_claim_cost`), and one more buffer is made when even that one
would be cleared far beyond the box: a frame's two layers of one shape (the
colour and the reflection, the alpha and the shadow) otherwise alternate over
one free buffer, each clearing the other's box every frame (docs/performance.md,
session 23).

A buffer of at least :data:`SPARE_MIN_BYTES` that had to be made new also gets
one spare of its kind and shape, made on a helper thread and written once, so
that its pages are in memory before a frame claims it.  A new buffer's pages
are faulted in by the first frame that writes it: at 3840×2160 a frame's five
layers are 370 MB, and the first full-resolution frame after a drag at proxy
resolution needs a second set (the engine's cache still holds the frame before
the drag).  It took 318–371 ms in the app, most of it in those faults, 2 MB huge
pages or not (the kernel may compact memory to find them); with the spares and
the larger pool of :data:`MAX_BYTES`, 217–234 ms (docs/performance.md, session 17).

Spares come one a shape, and only once a frame has had to make a buffer.  When the
frames of a drag are made in the engine's own process, the app's worker knows what
the frame after the release will take: :meth:`FrameBuffers.count_from` and
:meth:`FrameBuffers.counted` count what its last full-resolution frame took, and
:meth:`FrameBuffers.reserve` makes that many free buffers on a helper thread at
the lowest CPU priority while the drag runs (docs/performance.md, session 19).

A buffer that anything still holds (the engine's cache, the app's viewer, a
view of it) is never handed out.  Graph values are never written after they
are made, so a buffer is written only by the node that takes it from the pool,
before the value leaves the node.
"""
from __future__ import annotations

import os
import sys
import threading
import weakref
from dataclasses import dataclass

import numpy as np

from .layer_support import EMPTY, Box, forget_support, known_support, mark_support

#: Buffers smaller than this (bytes) are not pooled: a fresh one costs less than the bookkeeping.
MIN_BYTES = 1 << 20
#: At most this many buffers of one kind and shape: a frame makes up to five of one shape (alpha, a mask
#: per object, the shadow's enlargement), and the app holds about four frames at once (the one being made,
#: the cache's last, the one shown, one delivered to the GUI thread); with 8 the app's 1080p drag made
#: 1 one-channel buffer in 25 fresh (24: none).  Only buffers in use at once are made.
PER_SHAPE = 24
#: At most this many bytes pooled in all, held buffers included (two 4K frames' five buffers are 730 MB,
#: and a drag at 1/4 proxy pools a few hundred MB of small ones: with 1 GB the drag pushed the 4K
#: buffers out, and the full-resolution frame after it made all five anew); the free buffers of the
#: least recently asked-for kinds and shapes go first, and beyond it a buffer is a plain array.
MAX_BYTES = 2 << 30
#: ``sys.getrefcount`` of a buffer only the pool holds (its slot, and the call's argument).
_POOL_ONLY = 2
#: Buffers made new of at least this many bytes get a spare made ahead (module docstring): a
#: 1920×1080 three-channel layer (25 MB) and larger.
SPARE_MIN_BYTES = 16 << 20


@dataclass(eq=False)
class _Slot:
    array: np.ndarray
    photo: weakref.ref | None = None    #: the photo this buffer equals outside ``box`` (photo_outside)
    box: Box = EMPTY                    #: where it differs from that photo


def _area(box: Box) -> int:
    return max(0, box[1] - box[0]) * max(0, box[3] - box[2])


def _cleared(box: Box | None, filled: Box | None, shape: tuple) -> int:
    """Pixels :func:`_clear_box` zeroes for a last support ``box`` (None: unknown) and ``filled``."""
    if box == EMPTY:
        return 0
    return sum(_area(b) for b in _outside((0, shape[0], 0, shape[1]) if box is None else box, filled))


def _claim_cost(box: Box | None, filled: Box | None, shape: tuple) -> int:
    """How unsuited a free buffer whose last support is ``box`` (None: unknown) is to a caller
    that fills ``filled``: the pixels :func:`_clear_box` zeroes, less those of ``filled`` it
    covers (a buffer the same layer left last frame covers most: taking it leaves the buffers
    that other layers of the shape left to them)."""
    cleared = _cleared(box, filled, shape)
    if box == EMPTY or filled is None or filled == EMPTY:
        return cleared
    y0, y1, x0, x1 = (0, shape[0], 0, shape[1]) if box is None else box
    fy0, fy1, fx0, fx1 = filled
    return cleared - _area((max(y0, fy0), min(y1, fy1), max(x0, fx0), min(x1, fx1)))


def _outside(box: Box, filled: Box | None) -> list[Box]:
    """``box`` less ``filled``, as at most four boxes (rows above and below, then beside it)."""
    if filled is None or filled == EMPTY:
        return [box]
    y0, y1, x0, x1 = box
    fy0, fy1, fx0, fx1 = filled
    ry0, ry1 = max(y0, fy0), min(y1, fy1)
    parts = [(y0, min(y1, fy0), x0, x1), (max(y0, fy1), y1, x0, x1)]
    if ry0 < ry1:
        parts += [(ry0, ry1, x0, min(x1, fx0)), (ry0, ry1, max(x0, fx1), x1)]
    return [b for b in parts if b[0] < b[1] and b[2] < b[3]]


def _clear_box(a: np.ndarray, box: Box | None, filled: Box | None = None) -> None:
    """Zero ``a`` in ``box`` (None: everywhere), except in ``filled``, which its caller writes."""
    if box is None:
        if filled is None or filled == EMPTY:
            a.fill(0)
            return
        box = (0, a.shape[0], 0, a.shape[1])
    elif box == EMPTY:
        return
    for y0, y1, x0, x1 in _outside(box, filled):
        a[y0:y1, x0:x1] = 0


class FrameBuffers:
    """A pool of full-frame float32 buffers (thread-safe; :data:`FRAMES` is the engine's)."""

    def __init__(self, per_shape: int = PER_SHAPE, max_bytes: int = MAX_BYTES):
        self.per_shape, self.max_bytes = int(per_shape), int(max_bytes)
        #: (kind, shape) -> slots, in order of last use; "zeros" buffers and the Blend's "photo" ones apart
        self._slots: dict[tuple, list[_Slot]] = {}
        self._lock = threading.Lock()
        self.reused = self.made = 0                       #: counts, for tests and benchmarks
        self.spares = 0                                   #: spares made ahead (module docstring)
        self._making: set[tuple] = set()                  #: keys whose spare a helper thread is making
        self._counting: dict[tuple, int] | None = None    #: pooled buffers handed out since count_from()
        self.reserved = 0                                 #: buffers made ahead by reserve()

    def _counted(self, key: tuple) -> None:
        if self._counting is not None:
            self._counting[key] = self._counting.get(key, 0) + 1

    def count_from(self) -> None:
        """Start counting the pooled buffers handed out (claimed or made), by kind and shape,
        until :meth:`counted`: what one frame takes."""
        with self._lock:
            self._counting = {}

    def counted(self) -> dict[tuple, int]:
        """The counts since :meth:`count_from` (``{(kind, shape): buffers}``), and stop counting."""
        with self._lock:
            out, self._counting = self._counting or {}, None
        return out

    def free_count(self, key: tuple) -> int:
        """How many buffers of ``key`` (kind, shape) nothing but the pool holds."""
        with self._lock:
            return sum(1 for s in self._slots.get(key, ()) if sys.getrefcount(s.array) == _POOL_ONLY)

    def reserve(self, counts: dict[tuple, int], wait: bool = False) -> threading.Thread:
        """Make, on a helper thread, free buffers until the pool holds ``counts[key]`` free
        buffers of each key, their pages written: the frame that :meth:`counted` said takes
        them then faults in none (a full-resolution frame after a drag evaluated elsewhere,
        the engine's process, while the frame before the drag still holds a set of them).

        Only into the pool's room: free buffers of the least recently asked-for keys are
        dropped for them, never held ones; what does not fit is left to the frame.  ``wait``:
        return once done.  Returns the helper thread.
        """
        thread = threading.Thread(target=self._reserve, args=(dict(counts),), name="neucomp-frame-reserve",
                                  daemon=True)
        thread.start()
        if wait:
            thread.join()
        return thread

    def _reserve(self, counts: dict[tuple, int]) -> None:
        _lowest_priority()
        keep = set(counts)                      # never dropped to make room for each other
        for key, n in counts.items():
            shape = key[1]
            for _ in range(max(0, int(n) - self.free_count(key))):
                with self._lock:
                    slots = self._slots.get(key, [])
                    if len(slots) >= self.per_shape or not self._make_room(int(np.prod(shape)) * 4,
                                                                           drop_held=False, keep=keep):
                        break
                a = _written_zeros(shape)
                if a is None:
                    return
                with self._lock:
                    self._slots.setdefault(key, []).insert(0, _Slot(a))
                    self.reserved += 1

    def _free_slot(self, key: tuple, filled: Box | None = None) -> tuple[_Claimed | None, bool]:
        """Claim a buffer of ``key`` (its kind, ``"zeros"`` or ``"photo"``, and shape) that nothing
        else holds, and say whether a new buffer may join the pool.

        The pool keeps the buffers claimed or made most recently: when all of
        a key's are held, the one claimed longest ago (a frame the cache or the
        viewer keeps) is forgotten, as its holder will free it, to make room
        for the new one, which a drag's next frame is likely to free.  Of
        several free "zeros" buffers the one that suits ``filled`` best is taken
        (:func:`_claim_cost`): a frame's layers of one shape (the colour and
        the reflection) then keep to the buffers they left, which they
        overwrite, instead of clearing each other's boxes.
        """
        with self._lock:
            self._counted(key)
            slots = self._slots.pop(key, [])
            self._slots[key] = slots                    # most recently used key last
            free = [slot for slot in slots if sys.getrefcount(slot.array) == _POOL_ONLY]
            if len(free) > 1 and key[0] == "zeros":
                free.sort(key=lambda slot: _claim_cost(known_support(slot.array), filled, key[1]))
            if free and filled is not None and key[0] == "zeros" and len(slots) < self.per_shape:
                # The best one would be cleared in a box much larger than the caller fills: a frame's
                # two layers of this shape alternate over one free buffer then, each clearing the
                # other's box every frame.  One more buffer ends that (each keeps to its own).
                shape = key[1]
                to_clear = _cleared(known_support(free[0].array), filled, shape)
                if to_clear > max(4 * _area(filled), shape[0] * shape[1] // 8) \
                        and self._make_room(int(np.prod(shape)) * 4, drop_held=False):
                    return None, True
            if free:
                slot = free[0]
                slots.remove(slot)
                slots.append(slot)                      # most recently claimed last
                photo_ref, box = slot.photo, slot.box
                slot.photo, slot.box = None, EMPTY
                slot.array.flags.writeable = True             # its maker or the Blend sealed it
                # its next value is marked by its next maker; the last one's box says what to clear
                return _Claimed(slot.array, slot, photo_ref, box, forget_support(slot.array)), False
            if len(slots) >= self.per_shape:
                del slots[0]
            return None, self._make_room(int(np.prod(key[1])) * 4)

    def _make_room(self, incoming: int, drop_held: bool = True, keep=()) -> bool:
        """Drop buffers, least recently asked-for kinds and shapes first (free ones, then, when
        ``drop_held``, held ones, which their holders keep; none of the keys in ``keep``), until
        ``incoming`` more bytes fit in :attr:`max_bytes`; whether they do (called under the lock)."""
        total = incoming + sum(s.array.nbytes for slots in self._slots.values() for s in slots)
        for held in (False, True) if drop_held else (False,):
            for key in list(self._slots):
                if total <= self.max_bytes:
                    return True
                if key in keep:
                    continue
                slots = self._slots[key]
                for slot in list(slots):
                    if total > self.max_bytes and (held or sys.getrefcount(slot.array) == _POOL_ONLY):
                        slots.remove(slot)
                        total -= slot.array.nbytes
                if not slots:
                    del self._slots[key]
        return total <= self.max_bytes

    def _new(self, key: tuple, pooled: bool) -> tuple[np.ndarray, _Slot | None]:
        """A new buffer of ``key`` and, when ``pooled``, the pool's slot for it."""
        kind, shape = key
        a = np.zeros(shape, np.float32) if kind == "zeros" else np.empty(shape, np.float32)
        self.made += 1
        slot = None
        if pooled:
            slot = _Slot(a)
            with self._lock:
                self._slots.setdefault(key, []).append(slot)
                spare = a.nbytes >= SPARE_MIN_BYTES and key not in self._making
                if spare:
                    self._making.add(key)
            if spare:
                threading.Thread(target=self._make_spare, args=(key,), name="neucomp-frame-spare",
                                 daemon=True).start()
        return a, slot

    def _make_spare(self, key: tuple) -> None:
        """Make one buffer of ``key``, its pages written (zeros), and pool it as free (a helper thread)."""
        try:
            a = _written_zeros(key[1])
            if a is None:
                return                      # no spare: the frame that needs one makes it
            with self._lock:
                slots = self._slots.get(key)
                pooled = sum(x.array.nbytes for same in self._slots.values() for x in same)
                # only into room the pool has: a spare never pushes out a buffer in use
                if slots is not None and len(slots) < self.per_shape and pooled + a.nbytes <= self.max_bytes:
                    slots.insert(0, _Slot(a))   # claimed before the buffers last used
                    self.spares += 1
        finally:
            with self._lock:
                self._making.discard(key)

    def wait_for_spares(self, timeout: float = 10.0) -> bool:
        """Whether the spares being made are done within ``timeout`` seconds (for tests and benchmarks)."""
        import time
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if not self._making:
                    return True
            time.sleep(0.005)
        return False

    def zeros(self, shape: tuple[int, ...], filled: Box | None = None) -> np.ndarray:
        """An (H, W, C) float32 array of zeros, the caller's to write and then mark.

        Parameters
        ----------
        shape : tuple of int
            (H, W, C).
        filled : (y0, y1, x0, x1), optional
            A box the caller writes wholly next: there the array holds whatever
            the buffer's last user left (it is not cleared first).

        Returns
        -------
        (H, W, C) float32, C-contiguous, all 0; a pooled buffer when one of
        that shape is free (cleared in its last user's support box, or wholly
        when that user recorded none).  Mark it with
        :func:`~renderer.layer_support.mark_support` once written: its next
        user clears only that box.
        """
        shape = tuple(int(v) for v in shape)
        if int(np.prod(shape)) * 4 < MIN_BYTES:
            return np.zeros(shape, np.float32)
        claimed, room = self._free_slot(("zeros", shape), filled)
        if claimed is None:
            return self._new(("zeros", shape), room)[0]
        a = claimed.array
        _clear_box(a, claimed.support, filled)
        self.reused += 1
        return a

    def photo_outside(self, photo: np.ndarray, box: Box) -> np.ndarray:
        """An array equal to ``photo`` outside ``box`` (and anything inside it), for the caller to fill there.

        Parameters
        ----------
        photo : (H, W, C) float32
            A graph value (never modified in place).
        box : (y0, y1, x0, x1)
            End-exclusive pixels the caller writes next (all of them).

        Returns
        -------
        (H, W, C) float32, C-contiguous.  A pooled buffer that last held this
        same ``photo`` array has the photo copied back only in its last box,
        outside ``box``; another has the photo copied outside ``box``.
        """
        shape = tuple(photo.shape)
        if photo.dtype != np.float32 or photo.nbytes < MIN_BYTES or not photo.flags.c_contiguous:
            return _copy_outside(np.empty_like(photo), photo, box)
        claimed, room = self._free_slot(("photo", shape))
        if claimed is None:
            out, slot = self._new(("photo", shape), room)
            _copy_outside(out, photo, box)
        else:
            out, slot = claimed.array, claimed.slot
            if claimed.photo is not None and claimed.photo() is photo:
                for y0, y1, x0, x1 in _outside(claimed.box, box):     # where the caller does not write
                    out[y0:y1, x0:x1] = photo[y0:y1, x0:x1]
            else:
                _copy_outside(out, photo, box)
            self.reused += 1
        if slot is not None:
            with self._lock:
                slot.photo, slot.box = weakref.ref(photo), tuple(int(v) for v in box)
        return out

    def clear(self) -> None:
        """Drop every pooled buffer (those still in use stay with their holders)."""
        with self._lock:
            self._slots.clear()


def _written_zeros(shape: tuple[int, ...]) -> np.ndarray | None:
    """A float32 array of zeros of ``shape`` with its pages written (faulted in here rather than in
    a frame) and marked all zeros (its first user clears nothing); None when memory is short."""
    try:
        a = np.empty(shape, np.float32)
        a.fill(0.0)
    except MemoryError:
        return None
    return mark_support(a, EMPTY)


def _lowest_priority() -> None:
    """Give the calling thread the lowest CPU priority (Linux: ``setpriority`` of its thread id;
    elsewhere that call would lower the whole process, so nothing).  Buffers made ahead are
    faulted in while a drag runs: at nice 19 they take what the drag's threads leave."""
    if sys.platform.startswith("linux"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except OSError:
            pass


@dataclass(eq=False)
class _Claimed:
    array: np.ndarray               #: taken under the lock: no other thread can claim it now
    slot: _Slot
    photo: weakref.ref | None       #: the photo it last equalled outside ``box`` (photo_outside), or None
    box: Box
    support: Box | None             #: the support box its last maker recorded (zeros), or None


def _copy_outside(out: np.ndarray, photo: np.ndarray, box: Box) -> np.ndarray:
    """``out`` with ``photo``'s pixels outside ``box`` (four bands; the box itself is left)."""
    h, w = photo.shape[:2]
    y0, y1, x0, x1 = box
    if box == EMPTY:
        out[...] = photo
        return out
    for part in ((slice(0, y0), slice(None)), (slice(y1, h), slice(None)),
                 (slice(y0, y1), slice(0, x0)), (slice(y0, y1), slice(x1, w))):
        out[part] = photo[part]
    return out


#: The engine's pool (PRT Render's colour and alpha, the networks' enlargements, the Blend's composite).
FRAMES = FrameBuffers()
