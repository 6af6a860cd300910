"""Where numba keeps the tracer's compiled kernels: a folder named after their sources.

numba's own cache checks only the source file of each cached function, and
the kernels inline code from other files (``renderer.sh.fill_basis``, the
constants and helpers :mod:`datagen.surface_kernels` takes from
:mod:`datagen.kernels`).  A change there would leave stale machine code in
use, and a dataset must be a function of its command and the code.  So the
cache lives in a folder whose name is a hash of every source the kernels are
compiled from: any edit makes a new folder (older ones in the checkout's own
``__pycache__`` are removed).

Several processes fill one cache at once (the local executor's spawned
workers, Ray workers on a node, test workers) and numba's cache is not safe
for that (numba issues 4807 and 10128): ``save`` writes a function's index
before its data file, and two processes may give the same data file to two
signatures, so a third can load one signature's machine code for another and
crash, again on every later run.  :func:`njit` gives each cached kernel a
cache that reads under a shared lock and writes under an exclusive one
(``fcntl.flock`` on ``.neucomp-cache.lock`` in the cache folder).
"""
from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

_HERE = Path(__file__).resolve().parent
#: Every file whose code is compiled into the kernels.
KERNEL_SOURCES = (_HERE / "kernels.py", _HERE / "surface_kernels.py", _HERE.parent / "renderer" / "sh.py")
PREFIX = "numba-kernels-"


def sources_digest() -> str:
    """Short SHA-256 of the kernels' sources (hex)."""
    h = hashlib.sha256()
    for path in KERNEL_SOURCES:
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def use_source_keyed_cache() -> str | None:
    """Point numba's cache at a folder for the present sources; return it (None if the user chose one).

    A ``NUMBA_CACHE_DIR`` set by the user is left alone.  Otherwise the
    folder is ``datagen/__pycache__/numba-kernels-<digest>``, or under the
    user's cache folder where the package's own is not writable.  Call it
    before the kernels are defined (``datagen.kernels`` does).
    """
    import numba

    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    name = PREFIX + sources_digest()
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "neucomp"
    for base in (_HERE / "__pycache__", user_cache):
        try:
            base.mkdir(parents=True, exist_ok=True)
            folder = base / name
            folder.mkdir(exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            if base == _HERE / "__pycache__":       # this checkout's own: older sources' folders go
                for old in base.glob(PREFIX + "*"):
                    if old.name != name:
                        shutil.rmtree(old, ignore_errors=True)
            numba.config.CACHE_DIR = str(folder)
            return str(folder)
    folder = tempfile.mkdtemp(prefix=PREFIX)
    numba.config.CACHE_DIR = folder
    return folder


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
