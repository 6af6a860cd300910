"""Ctrl-C that is not lost where a library swallows KeyboardInterrupt.

trimesh (imported by the scene builder) catches ``BaseException`` around
its optional imports and in some methods, so a Ctrl-C that lands there
raises a KeyboardInterrupt nobody sees.  While :func:`watching` is active,
SIGINT also sets a flag, and :meth:`CtrlC.check` raises KeyboardInterrupt
again at points the caller chooses.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class CtrlC:
    """Whether Ctrl-C was pressed since :func:`watching` began."""

    def __init__(self) -> None:
        self.pressed = False

    def _handler(self, signum, frame) -> None:
        self.pressed = True
        raise KeyboardInterrupt

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed (even if its first KeyboardInterrupt was swallowed)."""
        if self.pressed:
            raise KeyboardInterrupt


_active: CtrlC | None = None


@contextlib.contextmanager
def watching() -> Iterator[CtrlC]:
    """Record SIGINT for the block; nested blocks share the outer record.

    Outside the main thread (where Python cannot set signal handlers) the
    record never changes and Ctrl-C behaves as usual.
    """
    global _active
    if _active is not None or threading.current_thread() is not threading.main_thread():
        yield _active or CtrlC()
        return
    watcher = CtrlC()
    previous = signal.signal(signal.SIGINT, watcher._handler)
    _active = watcher
    try:
        yield watcher
    finally:
        _active = None
        signal.signal(signal.SIGINT, previous)
