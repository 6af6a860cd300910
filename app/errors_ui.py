"""Showing failures to the user.

Every failure the user can cause reaches :func:`show_error`, a message box
that names the file or node and the reason (the engine's and renderer's
errors already say both).  As the last resort :func:`install_excepthook`
catches whatever else escapes (a bug), logs the traceback and shows it in a
dialog on the GUI thread, and the application keeps running.
"""
from __future__ import annotations

import sys
import threading
import traceback
from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtWidgets import QApplication, QMessageBox, QWidget

from renderer.errors import NeucompError

from .settings import logger


def show_error(parent: QWidget | None, title: str, message: str, details: str | None = None) -> None:
    """A critical message box; ``details`` (a traceback) go to the log only.
    Tests patch ``QMessageBox.critical`` to record the call instead of blocking."""
    logger().warning("%s: %s", title, message)
    if details:
        logger().warning("details:\n%s", details)
    QMessageBox.critical(parent, title, message)


def error_message(exc: BaseException) -> tuple[str, str | None]:
    """The text for a message box and, for unexpected errors, the traceback."""
    if isinstance(exc, NeucompError):
        return str(exc), None
    if isinstance(exc, MemoryError):
        return "Neucomp ran out of memory; the open work is unchanged.", None
    if isinstance(exc, OSError):
        name = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        return f"could not access{name}: {exc.strerror or exc}", None
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return f"internal error: {type(exc).__name__}: {exc}", tb


def report(parent: QWidget | None, title: str, exc: BaseException) -> None:
    """Show ``exc`` in a message box titled ``title``."""
    message, details = error_message(exc)
    if details:
        logger().error("%s\n%s", title, details)
    show_error(parent, title, message, details)


class _Relay(QObject):
    """Carries an exception raised on any thread to the GUI thread."""

    raised = Signal(str, str)


_relay: _Relay | None = None
_previous_hook = None


def _show_unexpected(message: str, details: str) -> None:
    app = QApplication.instance()
    parent = app.activeWindow() if isinstance(app, QApplication) else None
    show_error(parent, "Unexpected error", message + "\n\nThe open work is unchanged; the details are in the log.",
               details)


def _hook(exc_type, exc, tb) -> None:
    if issubclass(exc_type, KeyboardInterrupt):
        app = QApplication.instance()
        if app is not None:
            app.quit()
        return
    details = "".join(traceback.format_exception(exc_type, exc, tb))
    logger().error("unhandled exception\n%s", details)
    message = str(exc) if issubclass(exc_type, NeucompError) else f"{exc_type.__name__}: {exc}"
    try:
        sys.__stderr__.write(details)
    except Exception:  # noqa: BLE001
        pass
    if _relay is not None:
        _relay.raised.emit(message, details)


def _thread_hook(args) -> None:
    _hook(args.exc_type, args.exc_value, args.exc_traceback)


def install_excepthook() -> None:
    """Route every unhandled exception (GUI thread, the worker QThread and
    Python threads) to a logged dialog shown on the GUI thread."""
    global _relay, _previous_hook
    if _relay is None:
        _relay = _Relay()
        app = QApplication.instance()
        if app is not None and _relay.thread() is not app.thread():
            _relay.moveToThread(app.thread())
        _relay.raised.connect(_show_unexpected, Qt.ConnectionType.QueuedConnection)
    if sys.excepthook is not _hook:
        _previous_hook = sys.excepthook
        sys.excepthook = _hook
        threading.excepthook = _thread_hook
