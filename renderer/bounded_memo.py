"""A small thread-safe memo of at most a few entries, the least recently used dropped first.

The renderer and the nodes keep many such memos (pair shadows, placed triangles, prepared
objects, binned photos, …): a drag's frames ask again for what the last frames made, from the
evaluation's threads.  Callers compute a missing value outside the lock (two threads may both
compute it; the later one is kept) and check, where keys hold ``id()``\\ s, that a hit's value was
made from the very objects they have.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any, Hashable


class BoundedMemo:
    """At most ``size`` entries; :meth:`get` marks an entry used, :meth:`put` drops the least
    recently used ones over ``size``.  ``hits`` and ``misses`` count :meth:`get`'s answers."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"a memo of {size} entries keeps nothing")
        self.size = int(size)
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, default: Any = None) -> Any:
        """The value kept for ``key`` (now the most recently used), else ``default``."""
        with self._lock:
            if key not in self._entries:
                self.misses += 1
                return default
            self.hits += 1
            self._entries.move_to_end(key)
            return self._entries[key]

    def put(self, key: Hashable, value: Any) -> None:
        """Keep ``value`` for ``key``, dropping the least recently used entries over the size."""
        with self._lock:
            self._entries[key] = value
            self._entries.move_to_end(key)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
