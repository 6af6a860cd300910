"""Where the app keeps its state: settings (recent files, autosave interval,
window layout), the autosave folder and the log.

Everything lives under one folder: ``$NEUCOMP_STATE_DIR`` when set (the
tests point it at a temporary folder), else ``$XDG_STATE_HOME/neucomp`` or
``~/.local/state/neucomp``.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

from PySide6.QtCore import QSettings

MAX_RECENT = 10
DEFAULT_AUTOSAVE_S = 60

_log_ready = False


def state_dir() -> Path:
    """The app's state folder (created on first use)."""
    env = os.environ.get("NEUCOMP_STATE_DIR")
    if env:
        d = Path(env)
    else:
        base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
        d = Path(base) / "neucomp"
    d.mkdir(parents=True, exist_ok=True)
    return d


def settings() -> QSettings:
    """The app's settings file (INI in the state folder)."""
    return QSettings(str(state_dir() / "settings.ini"), QSettings.Format.IniFormat)


def setting_bool(key: str, default: bool) -> bool:
    """A yes/no preference (QSettings stores them as the strings "true"/"false")."""
    value = settings().value(key, default)
    if isinstance(value, str):
        return value.strip().lower() in ("true", "1", "yes")
    return bool(value)


def recent_files() -> list[str]:
    """Recently opened or saved files, newest first, existing ones only."""
    value = settings().value("recent_files", [])
    if isinstance(value, str):
        value = [value]
    return [v for v in (value or []) if isinstance(v, str) and os.path.exists(v)][:MAX_RECENT]


def add_recent_file(path: str | os.PathLike) -> list[str]:
    """Put ``path`` at the top of the recent files; returns the new list."""
    p = str(Path(path).resolve())
    files = [p] + [f for f in recent_files() if f != p]
    s = settings()
    s.setValue("recent_files", files[:MAX_RECENT])
    s.sync()
    return files[:MAX_RECENT]


def autosave_interval_s() -> int:
    """Seconds between autosaves (setting ``autosave_s``, or $NEUCOMP_AUTOSAVE_S)."""
    env = os.environ.get("NEUCOMP_AUTOSAVE_S")
    try:
        return max(1, int(env if env else settings().value("autosave_s", DEFAULT_AUTOSAVE_S)))
    except (TypeError, ValueError):
        return DEFAULT_AUTOSAVE_S


def viewer_roi() -> tuple[bool, tuple[int, int, int, int] | None]:
    """The viewer's region of interest as last left: (on, ``(x0, y0, x1, y1)``
    photo pixels, half-open, or None) (settings ``viewer/roi_on``, ``viewer/roi``)."""
    s = settings()
    on = str(s.value("viewer/roi_on", "false")).strip().lower() in ("true", "1", "yes")
    try:
        box = tuple(int(v) for v in str(s.value("viewer/roi", "")).split())
    except ValueError:
        box = ()
    ok = len(box) == 4 and box[2] > box[0] >= 0 and box[3] > box[1] >= 0
    return on, (box if ok else None)


def set_viewer_roi(on: bool, roi: tuple[int, int, int, int] | None) -> None:
    """Remember the viewer's region of interest (see :func:`viewer_roi`)."""
    s = settings()
    s.setValue("viewer/roi_on", "true" if on else "false")
    s.setValue("viewer/roi", " ".join(str(int(v)) for v in roi) if roi else "")
    s.sync()


def logger() -> logging.Logger:
    """The app's logger, writing to ``neucomp.log`` in the state folder."""
    global _log_ready
    log = logging.getLogger("neucomp.app")
    if not _log_ready:
        _log_ready = True
        log.setLevel(logging.INFO)
        try:
            handler = logging.FileHandler(state_dir() / "neucomp.log", encoding="utf-8")
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
            log.addHandler(handler)
        except OSError:
            pass
    return log
