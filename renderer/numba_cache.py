"""numba's disk cache made safe for several processes at once.

Several processes fill one cache at once (the local executor's spawned
workers, Ray workers on a node, test workers) and numba's cache is not safe
for that (numba issues 4807 and 10128): ``save`` writes a function's index
before its data file, and two processes may give the same data file to two
signatures, so a third can load one signature's machine code for another and
crash, again on every later run.  :func:`njit` gives each cached kernel a
cache that reads under a shared lock and writes under an exclusive one
(``fcntl.flock`` on ``.neucomp-cache.lock`` in the cache folder).  The path
tracer's kernels (:mod:`datagen.kernels`, through :mod:`datagen.jit_cache`)
and the renderer's (:mod:`renderer.cone_kernels`, :mod:`renderer.pair_kernels`,
:mod:`renderer.shadow_kernels`, :mod:`renderer.read_back`, :mod:`renderer.group_raster`) are
compiled with it.
"""
from __future__ import annotations

import contextlib
import fcntl
import functools
import os
import threading


#: The lock file in each numba cache folder (see the module docstring).
LOCK_NAME = ".neucomp-cache.lock"


@contextlib.contextmanager
def cache_lock(folder: str, *, exclusive: bool):
    """Hold ``folder/LOCK_NAME`` shared (readers) or exclusive (a writer) across processes.

    An unwritable or missing folder takes no lock: numba then neither reads
    a shared cache there nor writes one.
    """
    try:
        os.makedirs(folder, exist_ok=True)
        fd = os.open(os.path.join(folder, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)            # releases the lock


@functools.cache
def _locked_cache_class():
    from numba.core.caching import FunctionCache

    class LockedFunctionCache(FunctionCache):
        """numba's per-function disk cache, read and written under :func:`cache_lock`."""

        def load_overload(self, sig, target_context):
            with cache_lock(self.cache_path, exclusive=False):
                return super().load_overload(sig, target_context)

        def save_overload(self, sig, data):
            with cache_lock(self.cache_path, exclusive=True):
                return super().save_overload(sig, data)

    return LockedFunctionCache


def njit(**options):
    """``numba.njit(**options)``, whose disk cache (``cache=True``) is safe for several processes at once.

    Used as ``@njit(cache=True, ...)`` or ``njit(**options)(function)``.
    """
    import numba

    def decorate(function):
        dispatcher = numba.njit(**options)(function)
        if options.get("cache"):
            dispatcher._cache = _locked_cache_class()(dispatcher.py_func)
        return dispatcher

    return decorate


def compiled_at_first_call(function):
    """``function`` compiled by :func:`njit` (``cache=True, nogil=True, error_model="numpy"``) when it
    is first called, not when its module is imported: numba's own import takes about a second, and
    a module whose kernel a process never runs need not pay it.  The compiled dispatcher is the
    wrapper's ``compiled()`` (its ``signatures``, for tests)."""
    @functools.cache
    def compiled():
        return njit(cache=True, nogil=True, error_model="numpy")(function)

    @functools.wraps(function)
    def call(*args):
        return compiled()(*args)

    call.compiled = compiled
    return call


def warm_frame_kernels() -> None:
    """Load the compiled kernels a frame of the default graph runs (compiling them the first time
    on a machine), so that the first frame does not pay for it: numba's own start is about a second
    here, a kernel's first compilation a second or two more.  The engine's own process calls it
    before it says it is ready (:mod:`nodes.engine_process`)."""
    import numpy as np

    from . import fast_blend, glossy, group_raster, read_back, shadow_kernels
    from .prt_field import ShadowField
    b = np.zeros((4, 4, 3), np.float32)
    a = np.zeros((4, 4, 1), np.float32)
    fast_blend.blend_frame(b, a, a, b, b)
    glossy.glossy_blur(b, np.ones((4, 4)), np.ones((4, 4)), rect=(1, 1, 3, 3))
    field = ShadowField(np.zeros((2, 2, 9), np.float32), np.zeros(2), 1.0)
    read_back.arrange(np.zeros((1, 4, 4, 4), np.float32), 3, 2)
    still = group_raster.SampleRaster(np.zeros(17, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32),
                                      np.full(16, np.inf, np.float32), (4, 4), 1)
    group_raster.composite((4, 4), np.zeros((4, 4, 3), np.float32), np.zeros((4, 4), np.float32), (1.0, 10.0),
                           (0, 0), still, (0, 0), np.zeros((1, 3), np.float32))
    shadow_kernels.floor_shadow_sum([(field, np.eye(4), np.eye(9), (0, 0, 4, 4))], np.zeros((4, 4, 3)),
                                    np.ones((4, 4), bool), np.ones(9), 1.0)


_WARMING: list = []
_WARM_LOCK = threading.Lock()


def warm_frame_kernels_in_background() -> None:
    """:func:`warm_frame_kernels` on a daemon thread, once a process: beside the first frame's
    other work (reading the photo, the camera, the networks' sessions) rather than in it."""
    with _WARM_LOCK:
        if _WARMING:
            return
        thread = threading.Thread(target=warm_frame_kernels, name="neucomp-warm-kernels", daemon=True)
        _WARMING.append(thread)
    thread.start()
