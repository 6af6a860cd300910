"""numpy's BLAS thread count for real-time work (see renderer/__init__.py): one thread,
or ``NEUCOMP_BLAS_THREADS``, set with threadpoolctl when numpy was imported before the
renderer could set ``OPENBLAS_NUM_THREADS``."""
from __future__ import annotations

import os
import threading

_DONE = threading.Event()
_LOCK = threading.Lock()


def limit_blas_threads() -> int | None:
    """Limit numpy's BLAS to ``NEUCOMP_BLAS_THREADS`` threads (default 1), once per process.

    Returns
    -------
    int or None
        The limit applied, or None when threadpoolctl is missing (nothing done).
    """
    if _DONE.is_set():
        return int(os.environ.get("NEUCOMP_BLAS_THREADS", "1"))
    with _LOCK:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:                     # pragma: no cover - a dependency of the project
            return None
        n = max(1, int(os.environ.get("NEUCOMP_BLAS_THREADS", "1")))
        threadpool_limits(limits=n, user_api="blas")
        _DONE.set()
        return n
