"""Keep freed memory in the process's heap, for processes that render scene after scene.

The tracer allocates and frees arrays of a few megabytes for every wavefront.
By default glibc's malloc maps such arrays from the kernel afresh and gives
them back when they are freed, so every 4 KiB page of them costs a page
fault the next time (5,000–10,000 faults per 128-px scene at 32 spp, a few
per cent of its time on this machine).  :func:`keep_freed_memory` raises the
sizes above which malloc does so: the process then reuses its own freed
memory, and its size stays at the peak of one render.
"""
from __future__ import annotations

import ctypes
import sys

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: Arrays up to this size come from the heap, mapped once and reused.
MMAP_THRESHOLD_BYTES = 256 << 20


def keep_freed_memory() -> bool:
    """Make glibc's malloc serve large arrays from the heap and keep freed memory there.

    Returns whether it took effect (False where the C library is not glibc).
    Process-wide: call it in a process that does nothing but generate data
    (a dataset worker, the benchmark).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) and mallopt(_M_TRIM_THRESHOLD, 2 * MMAP_THRESHOLD_BYTES))
