"""The timeline: the graph's current frame, and the keys of the selected node.

A bar (a dock of the main window, as Blender's timeline and Nuke's viewer
frame bar): a frame slider with the selected node's keys drawn on it as
diamonds, the frame in a spin box, the range (first, last: the graph's
``ui.timeline``, else 1–48 widened to every key), previous/next key, play,
Set Key, Delete Key and the interpolation of the key at the current frame.

Moving the frame calls :meth:`nodes.graph.Graph.go_to_frame`: every animated
parameter takes its value at that frame (so Properties shows the interpolated
value and the viewer evaluates the frame).  Every key edit is one
:class:`~app.timeline_commands.SetKeysCommand`; an edit of an animated parameter
anywhere else (Properties, a drag in the viewer) keys it at the current frame
(:class:`~app.commands.SetParamsCommand`'s auto-key).
"""
from __future__ import annotations

import math

from PySide6.QtCore import QPointF, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QPainter, QPolygonF
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QSizePolicy, QSlider, QSpinBox, QStyle,
                               QStyleOptionSlider, QToolButton, QWidget)

from nodes.animation import INTERPOLATIONS, Key
from nodes.errors import GraphError
from nodes.keyframes import key_params

from .commands import SetUiCommand
from .document import Document
from .timeline_commands import SetKeysCommand, frame_range, keys_at, keys_set_at, node_key_frames

FPS = 24.0
KEY_COLOUR = QColor("#f2c84b")           # Blender's keyframe yellow
CURRENT_KEY_COLOUR = QColor("#ffffff")


class KeySlider(QSlider):
    """A horizontal frame slider that draws key diamonds at ``key_frames``."""

    def __init__(self, parent=None) -> None:
        super().__init__(Qt.Orientation.Horizontal, parent)
        self.key_frames: list[float] = []
        self.setMinimumWidth(120)

    def frame_to_x(self, frame: float) -> float:
        """The widget x (pixels) of the slider handle's centre at ``frame``."""
        opt = QStyleOptionSlider()
        self.initStyleOption(opt)
        groove = self.style().subControlRect(QStyle.ComplexControl.CC_Slider, opt,
                                             QStyle.SubControl.SC_SliderGroove, self)
        handle = self.style().subControlRect(QStyle.ComplexControl.CC_Slider, opt,
                                             QStyle.SubControl.SC_SliderHandle, self)
        span = max(1, self.maximum() - self.minimum())
        left, width = groove.x() + handle.width() / 2.0, groove.width() - handle.width()
        return left + (frame - self.minimum()) / span * width

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt's name
        super().paintEvent(event)
        if not self.key_frames:
            return
        painter = QPainter(self)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        y, r = self.height() - 5.0, 4.0
        for f in self.key_frames:
            if not self.minimum() <= f <= self.maximum():
                continue
            x = self.frame_to_x(f)
            painter.setPen(Qt.PenStyle.NoPen)
            painter.setBrush(CURRENT_KEY_COLOUR if f == self.value() else KEY_COLOUR)
            painter.drawPolygon(QPolygonF([QPointF(x, y - r), QPointF(x + r, y), QPointF(x, y + r),
                                           QPointF(x - r, y)]))
        painter.end()


class Timeline(QWidget):
    """The frame bar.  ``message(str)``: a line for the status bar (a refused frame)."""

    message = Signal(str)

    def __init__(self, doc: Document, parent=None) -> None:
        super().__init__(parent)
        self.setObjectName("timeline")
        self.doc = doc
        self.node_id: str | None = None
        self.timer = QTimer(self)
        self.timer.setInterval(int(1000 / FPS))
        self.timer.timeout.connect(self._tick)
        row = QHBoxLayout(self)
        row.setContentsMargins(6, 2, 6, 2)
        row.setSpacing(4)

        def button(text: str, tip: str, slot) -> QToolButton:
            b = QToolButton()
            b.setText(text)
            b.setToolTip(tip)
            b.clicked.connect(lambda _=False: slot())
            row.addWidget(b)
            return b

        self.first = QSpinBox()
        self.last = QSpinBox()
        for spin, tip in ((self.first, "first frame of the timeline"), (self.last, "last frame of the timeline")):
            spin.setRange(-99999, 99999)
            spin.setToolTip(tip)
            spin.setKeyboardTracking(False)
        row.addWidget(self.first)
        button("|◀", "first frame (Shift+Left)", self.go_first)
        button("◀◆", "previous key (Alt+Left)", self.previous_key)
        self.play_button = button("▶", "play / stop (Alt+A)", self.toggle_play)
        button("◆▶", "next key (Alt+Right)", self.next_key)
        button("▶|", "last frame (Shift+Right)", self.go_last)
        self.slider = KeySlider()
        self.slider.setToolTip("the current frame; diamonds: the keys of the selected node")
        row.addWidget(self.slider, 1)
        row.addWidget(self.last)
        self.frame_spin = QSpinBox()
        self.frame_spin.setRange(-99999, 99999)
        self.frame_spin.setToolTip("the current frame (Left / Right: one frame back / on)")
        self.frame_spin.setKeyboardTracking(False)
        row.addWidget(QLabel("frame"))
        row.addWidget(self.frame_spin)
        self.key_button = button("◆ Set Key", "key the selected node's parameters at this frame (I)", self.set_key)
        self.delete_button = button("✕ Key", "delete the selected node's keys at this frame (Alt+I)",
                                    self.delete_key)
        self.interp = QComboBox()
        self.interp.addItems(list(INTERPOLATIONS))
        self.interp.setToolTip("interpolation after the key at this frame (and of new keys)")
        row.addWidget(self.interp)
        self.info = QLabel("")
        self.info.setObjectName("dim")
        self.info.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.info.setMinimumWidth(130)
        row.addWidget(self.info)
        self.slider.valueChanged.connect(self.go_to)
        self.frame_spin.valueChanged.connect(self.go_to)
        self.first.valueChanged.connect(lambda _: self._range_edited())
        self.last.valueChanged.connect(lambda _: self._range_edited())
        self.interp.activated.connect(lambda _: self.set_interpolation(self.interp.currentText()))
        doc.graph_replaced.connect(self.graph_replaced)
        doc.graph_event.connect(self._on_event)
        self.graph_replaced()

    # ------------------------------------------------------------- state
    @property
    def frame(self) -> int:
        return self.slider.value()

    def graph_replaced(self) -> None:
        """A new graph: its range, its first frame, no node."""
        self.stop()
        self.node_id = None
        self._show_range(*frame_range(self.doc.graph))
        first = self.first.value()
        self._set_widgets(first)
        self.go_to(first, force=True)

    def set_node(self, node_id: str | None) -> None:
        """The node whose keys the bar shows and edits (None: none)."""
        self.node_id = node_id if node_id in self.doc.graph.nodes else None
        self._refresh()

    def _show_range(self, first: int, last: int) -> None:
        for w, v in ((self.first, first), (self.last, last)):
            w.blockSignals(True)
            w.setValue(v)
            w.blockSignals(False)
        self.slider.blockSignals(True)
        self.slider.setRange(first, last)
        self.slider.blockSignals(False)

    def _set_widgets(self, frame: int) -> None:
        for w in (self.slider, self.frame_spin):
            w.blockSignals(True)
            w.setValue(frame)
            w.blockSignals(False)

    def _range_edited(self) -> None:
        first, last = self.first.value(), self.last.value()
        if first > last:
            self._show_range(*frame_range(self.doc.graph))
            return
        self.doc.execute(SetUiCommand(self.doc.graph, "timeline", {"first": first, "last": last},
                                      "Timeline range", merge_key="timeline-range"))

    # ------------------------------------------------------------- frames
    def go_to(self, frame: int, force: bool = False) -> None:
        """Make ``frame`` current (the viewer evaluates it)."""
        frame = int(frame)
        if frame < self.slider.minimum() or frame > self.slider.maximum():
            self._show_range(min(frame, self.slider.minimum()), max(frame, self.slider.maximum()))
        self._set_widgets(frame)
        if not force and self.doc.graph.frame == frame:
            return
        try:
            self.doc.graph.go_to_frame(frame)
        except GraphError as exc:
            self.message.emit(f"⚠ frame {frame}: {exc}")
        self._refresh()

    def step(self, delta: int) -> None:
        self.go_to(self.frame + delta)

    def go_first(self) -> None:
        self.go_to(self.slider.minimum())

    def go_last(self) -> None:
        self.go_to(self.slider.maximum())

    def _frames(self) -> list[float]:
        """The keys to jump between: the selected node's, else every node's."""
        if self.node_id is not None:
            return node_key_frames(self.doc.graph, self.node_id)
        return sorted({f for n in self.doc.graph.animation for f in node_key_frames(self.doc.graph, n)})

    def previous_key(self) -> None:
        before = [f for f in self._frames() if f < self.frame]
        if before:
            self.go_to(math.floor(before[-1]))

    def next_key(self) -> None:
        after = [f for f in self._frames() if f > self.frame]
        if after:
            self.go_to(math.ceil(after[0]))

    def toggle_play(self) -> None:
        if self.timer.isActive():
            self.stop()
        else:
            self.timer.start()
            self.play_button.setText("■")

    def stop(self) -> None:
        self.timer.stop()
        self.play_button.setText("▶")

    def _tick(self) -> None:
        self.go_to(self.frame + 1 if self.frame < self.slider.maximum() else self.slider.minimum())

    # ------------------------------------------------------------- keys
    def keys_here(self) -> dict[str, Key]:
        """The selected node's keys at the current frame, by parameter."""
        return keys_at(self.doc.graph, self.node_id, self.frame)

    def set_key(self) -> bool:
        """Key every parameter of :func:`nodes.keyframes.key_params` of the selected node
        at the current frame with its current value (one undo step)."""
        if self.node_id is None:
            self.message.emit("Set Key: select a node first")
            return False
        graph, f = self.doc.graph, self.frame
        interp = self.interp.currentText()
        names = key_params(graph, self.node_id)
        if not names:
            self.message.emit(f"Set Key: {self.node_id} has no parameter to key")
            return False
        new = keys_set_at(graph, self.node_id, names, f, interp)
        return self.doc.execute(SetKeysCommand(graph, self.node_id, new, f"Set key {self.node_id} at {f}"))

    def delete_key(self) -> bool:
        """Remove the selected node's keys at the current frame (one undo step)."""
        here = self.keys_here()
        if not here:
            self.message.emit(f"Delete Key: {self.node_id or 'no node'} has no key at frame {self.frame}")
            return False
        graph = self.doc.graph
        new = {name: [k for k in graph.keys(self.node_id, name) if k.frame != self.frame] for name in here}
        return self.doc.execute(SetKeysCommand(graph, self.node_id, new,
                                               f"Delete key {self.node_id} at {self.frame}"))

    def set_interpolation(self, interp: str) -> bool:
        """The interpolation after the selected node's keys at the current frame (or of new keys)."""
        here = self.keys_here()
        if not here or all(k.interp == interp for k in here.values()):
            return False
        graph = self.doc.graph
        new = {name: [Key(k.frame, k.value, interp) if k.frame == self.frame else k
                      for k in graph.keys(self.node_id, name)] for name in here}
        return self.doc.execute(SetKeysCommand(graph, self.node_id, new,
                                               f"{interp.capitalize()} key {self.node_id} at {self.frame}"))

    # ------------------------------------------------------------- views
    def _on_event(self, event) -> None:
        if event.kind == "keys_changed" and event.node_id == self.node_id:
            self._refresh()
        elif event.kind == "node_removed" and event.node_id == self.node_id:
            self.set_node(None)
        elif event.kind == "ui_changed" and event.detail.get("key") == "timeline":
            first, last = frame_range(self.doc.graph)
            f = int(self.doc.graph.frame if self.doc.graph.frame is not None else first)
            self._show_range(min(first, f), max(last, f))       # the current frame stays on the bar
            self._set_widgets(f)

    def _refresh(self) -> None:
        frames = node_key_frames(self.doc.graph, self.node_id)
        self.slider.key_frames = frames
        self.slider.update()
        here = self.keys_here()
        self.delete_button.setEnabled(bool(here))
        self.key_button.setEnabled(self.node_id is not None)
        if here:
            self.interp.setCurrentText(next(iter(here.values())).interp)
        if self.node_id is None:
            self.info.setText("")
        else:
            names = sorted(self.doc.graph.animation.get(self.node_id, {}))
            self.info.setText(f"{self.node_id}: {len(frames)} key{'s' if len(frames) != 1 else ''}"
                              + (f" ({', '.join(names)})" if names else ""))
