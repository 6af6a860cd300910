"""Where numba keeps the tracer's compiled kernels: a folder named after their sources.

numba's own cache checks only the source file of each cached function, and
the kernels inline code from other files (``renderer.sh.fill_basis``, the
constants and helpers :mod:`datagen.surface_kernels` takes from
:mod:`datagen.kernels`).  A change there would leave stale machine code in
use, and a dataset must be a function of its command and the code.  So the
cache lives in a folder whose name is a hash of every source the kernels are
compiled from: any edit makes a new folder (older ones in the checkout's own
``__pycache__`` are removed).

The kernels are compiled with :func:`renderer.numba_cache.njit`, whose
cache is safe for several processes at once (re-exported here).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from renderer.numba_cache import LOCK_NAME, _locked_cache_class, cache_lock, njit  # noqa: F401 (re-exported)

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
