"""Autosave and crash recovery.

While the app runs, each window owns one session file
``<state>/autosave/session-<pid>-<n>.json``: the graph document, the file it
belongs to, its folder (relative paths in the graph resolve against it) and
the scene state (viewer target, exposure).  It is written atomically at an
interval while there are unsaved changes and before crash-prone operations
(opening photos, objects and models, starting jobs), and removed when the
window closes normally.  A session file whose process is gone is the trace
of a crash: the next start offers to recover it.
"""
from __future__ import annotations

import itertools
import json
import os
import socket
import time
from pathlib import Path
from typing import Callable

from PySide6.QtCore import QObject, QTimer

from renderer.atomic import atomic_write_text

from .document import Document
from .settings import autosave_interval_s, logger, state_dir

_numbers = itertools.count(1)


def autosave_dir() -> Path:
    d = state_dir() / "autosave"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def find_recoverable() -> list[dict]:
    """Session files left by processes that are gone, newest first; each dict
    has ``file`` (the session file) and the saved fields."""
    found = []
    for path in autosave_dir().glob("session-*.json"):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if not isinstance(data, dict) or not isinstance(data.get("graph"), dict):
            continue
        pid = data.get("pid")
        same_host = data.get("host") == socket.gethostname()
        if isinstance(pid, int) and same_host and (pid == os.getpid() or _alive(pid)):
            continue
        data["file"] = str(path)
        found.append(data)
    found.sort(key=lambda d: d.get("saved_at", 0), reverse=True)
    return found


def discard(entry: dict) -> None:
    """Delete a recovered (or refused) session file."""
    try:
        Path(entry["file"]).unlink()
    except OSError:
        pass


class Autosaver(QObject):
    """Writes the document's session file at an interval and on request."""

    def __init__(self, doc: Document, scene_state: Callable[[], dict], parent=None,
                 interval_s: int | None = None) -> None:
        super().__init__(parent)
        self.doc = doc
        self.scene_state = scene_state
        self.path = autosave_dir() / f"session-{os.getpid()}-{next(_numbers)}.json"
        self.saves = 0
        self.last_reason = ""
        self.timer = QTimer(self)
        self.timer.setInterval(1000 * (interval_s or autosave_interval_s()))
        self.timer.timeout.connect(lambda: self.save_now("interval"))
        self.timer.start()

    def save_now(self, reason: str) -> bool:
        """Write the session file if there is unsaved work; returns whether it wrote."""
        if not self.doc.is_modified():
            self.clear()
            return False
        try:
            data = {
                "pid": os.getpid(), "host": socket.gethostname(), "saved_at": time.time(), "reason": reason,
                "graph_path": str(self.doc.path) if self.doc.path else None,
                "base_dir": self.doc.graph.base_dir,
                "scene": self.scene_state(),
                "graph": json.loads(self.doc.snapshot_text()),
            }
            atomic_write_text(self.path, json.dumps(data, indent=1))
        except Exception:  # noqa: BLE001 - autosave must never disturb the user's work
            logger().exception("autosave failed")
            return False
        self.saves += 1
        self.last_reason = reason
        return True

    def clear(self) -> None:
        """No unsaved work any more (saved, or undone back to the file)."""
        try:
            self.path.unlink()
        except OSError:
            pass

    def close_clean(self) -> None:
        """The window closed normally: nothing to recover."""
        self.timer.stop()
        self.clear()
