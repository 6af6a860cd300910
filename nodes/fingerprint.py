"""Content fingerprints of files and canonical hashes of parameters, the
ingredients of the evaluator's cache keys."""
from __future__ import annotations

import hashlib
import json
import os
import stat
import threading
from typing import Any

_memo: dict[tuple[str, int, int], str] = {}
_lock = threading.Lock()


def file_fingerprint(path: str) -> str:
    """sha256 of a file's content (memoised by path, size and mtime); of a folder,
    a digest of its files' names and fingerprints (not recursive).

    A missing or unreadable file gets a fingerprint that says so, so the node
    that reads it runs (and reports the real error) instead of hitting a
    stale cache entry.
    """
    try:
        st = os.stat(path)
    except OSError:
        return f"missing:{path}"
    if stat.S_ISDIR(st.st_mode):    # a folder of files (a cube map's six faces): its files' fingerprints
        try:
            names = sorted(n for n in os.listdir(path) if os.path.isfile(os.path.join(path, n)))
        except OSError:
            return f"unreadable:{path}"
        return "folder:" + _digest_parts(*(f"{n}:{file_fingerprint(os.path.join(path, n))}" for n in names))
    if not stat.S_ISREG(st.st_mode):      # (one stat a call: a frame asks for each file's)
        return f"not-a-file:{path}"
    key = (path, st.st_size, st.st_mtime_ns)
    with _lock:
        if key in _memo:
            return _memo[key]
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return f"unreadable:{path}"
    digest = h.hexdigest()
    with _lock:
        _memo[key] = digest
    return digest


def _digest_parts(*parts: str) -> str:
    return digest(*parts)


def canonical_json(value: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces) used inside cache keys."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=repr)


def digest(*parts: str) -> str:
    """sha256 hex of the parts joined by NUL."""
    return hashlib.sha256("\0".join(parts).encode("utf-8")).hexdigest()
