"""Synthetic mouse gestures sent to widgets as real Qt events (the scripted
drag of ``neucomp bench gui`` and the tests): they go through the same
event handlers as a user's mouse."""
from __future__ import annotations

from PySide6.QtCore import QEvent, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QWidget

_KINDS = {"press": QEvent.Type.MouseButtonPress, "move": QEvent.Type.MouseMove,
          "release": QEvent.Type.MouseButtonRelease}


def send_mouse(widget: QWidget, kind: str, pos: QPointF, *,
               modifiers: Qt.KeyboardModifier = Qt.KeyboardModifier.NoModifier,
               button: Qt.MouseButton = Qt.MouseButton.LeftButton) -> None:
    """Deliver one mouse event at widget position ``pos``.  ``move`` events
    carry the button as held (a drag)."""
    pos = QPointF(pos)
    global_pos = QPointF(widget.mapToGlobal(pos.toPoint()))
    held = Qt.MouseButton.NoButton if kind == "release" else button
    event = QMouseEvent(_KINDS[kind], pos, global_pos, Qt.MouseButton.NoButton if kind == "move" else button,
                        held, modifiers)
    QApplication.sendEvent(widget, event)


def drag(widget: QWidget, points: list, *, modifiers=Qt.KeyboardModifier.NoModifier, between=None) -> None:
    """Press at the first point, move through the rest, release at the last;
    ``between()`` runs after each move (e.g. to process events).  A point may
    be a callable returning the position, evaluated when its event is sent
    (the widget's mapping may change during the drag)."""
    def at(p) -> QPointF:
        return p() if callable(p) else p
    send_mouse(widget, "press", at(points[0]), modifiers=modifiers)
    for p in points[1:]:
        send_mouse(widget, "move", at(p), modifiers=modifiers)
        if between is not None:
            between()
    send_mouse(widget, "release", at(points[-1]), modifiers=modifiers)
