"""The properties panel: the selected node's parameters as a form (built
from its schema: kind, range, choices, description), its bypass switch and
its output overrides.  Every change is an undo command; consecutive changes
of one field (spin box arrows, wheel) merge into one undo step until the
field loses focus.

Animated parameters show their value at the timeline's current frame; the
label of one is marked ◆ (yellow) on a key, ◇ (green) between keys, and an
edit of it keys it at the current frame (auto-key, app/commands.py)."""
from __future__ import annotations

import itertools
import json
import math
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGridLayout,
                               QGroupBox, QHBoxLayout, QLabel, QLineEdit, QPushButton, QScrollArea, QSpinBox,
                               QToolButton, QVBoxLayout, QWidget)

from nodes.evaluate import NodeRun
from nodes.schema import Param
from nodes.types import PortType

from .commands import SetBypassCommand, SetParamsCommand
from .document import Document

FLOAT_LIMIT = 1e9
ON_KEY_STYLE = "color: #f2c84b;"       # Blender's colours: keyed at this frame
ANIMATED_STYLE = "color: #9fd37a;"     # animated, between keys


def _spin_step(p: Param) -> float:
    if p.minimum is not None and p.maximum is not None and math.isfinite(p.maximum - p.minimum):
        span = p.maximum - p.minimum
        return 10 ** math.floor(math.log10(span / 100)) if span > 0 else 0.1
    return 0.1


def describe_override(ov) -> str:
    if ov is None:
        return "computed"
    if ov.kind == "file":
        return f"◆ file: {ov.path}"
    return "◆ constant " + json.dumps(ov.value)


class PropertiesPanel(QWidget):
    """Signals ``override_requested(node, port, kind)`` with kind ``file``,
    ``constant``, ``paint`` or ``clear`` (the window runs the dialogs)."""

    override_requested = Signal(str, str, str)
    #: ``pin_requested(node)``: freeze an SH Lighting node's estimate into its coefficients
    pin_requested = Signal(str)

    def __init__(self, doc: Document, parent=None) -> None:
        super().__init__(parent)
        self.doc = doc
        #: ``path_check(node_id, param, path) -> bool``: the window reads a
        #: file a path parameter names before it is set (bad files: a message)
        self.path_check = None
        self.node_id: str | None = None
        self.editors: dict[str, tuple[Param, Any]] = {}
        self.labels: dict[str, QLabel] = {}
        self._sessions = itertools.count(1)
        self._session: dict[str, int] = {}
        self.run: NodeRun | None = None
        self._preview_value = None
        self.error: str | None = None
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        self.scroll = QScrollArea()
        self.scroll.setWidgetResizable(True)
        outer.addWidget(self.scroll)
        doc.graph_event.connect(self._on_event)
        doc.graph_replaced.connect(lambda: self.show_node(None))
        self.show_node(None)

    # ------------------------------------------------------------- building
    def show_node(self, node_id: str | None) -> None:
        if node_id is not None and node_id not in self.doc.graph.nodes:
            node_id = None
        self.node_id = node_id
        self.editors = {}
        self.labels = {}
        body = QWidget()
        layout = QVBoxLayout(body)
        layout.setContentsMargins(8, 8, 8, 8)
        layout.setSpacing(8)
        if node_id is None:
            hint = QLabel("Select a node to see its parameters.\n\nTab or Shift+A in the node graph adds one.")
            hint.setObjectName("dim")
            hint.setWordWrap(True)
            layout.addWidget(hint)
            layout.addStretch(1)
            self.scroll.setWidget(body)
            return
        node = self.doc.graph.nodes[node_id]
        schema = node.schema
        head = QLabel(node_id)
        head.setObjectName("heading")
        sub = QLabel(f"{schema.title} · {schema.type_id} v{schema.version} · {schema.category}")
        sub.setObjectName("dim")
        desc = QLabel(schema.description)
        desc.setWordWrap(True)
        layout.addWidget(head)
        layout.addWidget(sub)
        layout.addWidget(desc)
        if schema.bypass:
            self.bypass = QCheckBox("Disable (bypass) — passes " + ", ".join(f"{i} → {o}" for o, i in schema.bypass.items()))
            self.bypass.setChecked(node.bypass)
            self.bypass.toggled.connect(self._bypass_toggled)
            layout.addWidget(self.bypass)
        else:
            self.bypass = None
        if schema.params:
            box = QGroupBox("Parameters")
            form = QFormLayout(box)
            form.setLabelAlignment(Qt.AlignmentFlag.AlignRight)
            for p in schema.params:
                editor = self._editor(p, node.params.get(p.name))
                label = QLabel(p.name)
                label.setToolTip(p.description)
                editor.setToolTip(p.description)
                form.addRow(label, editor)
                self.editors[p.name] = (p, editor)
                self.labels[p.name] = label
            layout.addWidget(box)
            self._refresh_keys()
        self.preview = None
        if any(p.type in (PortType.SH, PortType.SH_RGB) for p in schema.outputs):
            # the lighting the node gives, as a lit sphere and a lat-long panorama
            self.preview = QLabel("")
            self.preview.setObjectName("shPreview")
            self.preview.setToolTip("the node's lighting: a diffuse sphere seen from the camera, and the "
                                    "radiance as a lat-long panorama (Z up, +X at the centre)")
            layout.addWidget(self.preview)
            self.set_preview(None)
        if schema.type_id == "sh_light":
            pin = QPushButton("Pin lighting as coefficients")
            pin.setToolTip("Freeze the lighting this node gives now (an estimate from the photo, a panorama, "
                           "with yaw and intensity) into mode 'coefficients', so it no longer follows the photo")
            pin.clicked.connect(lambda _=False, n=node_id: self.pin_requested.emit(n))
            layout.addWidget(pin)
        if schema.outputs:
            box = QGroupBox("Outputs and overrides")
            grid = QGridLayout(box)
            for k, port in enumerate(schema.outputs):
                name = QLabel(f"{port.name} <span style='color:#888'>({port.type.value})</span>")
                name.setToolTip(port.description)
                state = QLabel(describe_override(node.overrides.get(port.name)))
                state.setWordWrap(True)
                if port.name in node.overrides:
                    state.setStyleSheet("color: #ffaa28;")
                grid.addWidget(name, 2 * k, 0)
                grid.addWidget(state, 2 * k, 1, 1, 4)
                kinds = [("file", "File…")]
                if port.type in (PortType.IMAGE, PortType.MASK, PortType.SH, PortType.SH_RGB):
                    kinds.append(("constant", "Constant…"))
                if port.type == PortType.MASK:
                    kinds.append(("paint", "Paint…"))
                if port.type in (PortType.IMAGE, PortType.MASK, PortType.STACK, PortType.SH, PortType.SH_RGB):
                    for j, (kind, text) in enumerate(kinds + [("clear", "Clear")]):
                        b = QToolButton()
                        b.setText(text)
                        b.setEnabled(kind != "clear" or port.name in node.overrides)
                        if kind == "file" and port.type in (PortType.SH, PortType.SH_RGB):
                            b.setEnabled(False)
                            b.setToolTip("SH lighting is overridden by a constant of 9 numbers (RGB: 27, "
                                         "c0.R, c0.G, c0.B, c1.R, …)")
                        b.clicked.connect(lambda _=False, n=node_id, pn=port.name, kd=kind:
                                          self.override_requested.emit(n, pn, kd))
                        grid.addWidget(b, 2 * k + 1, 1 + j)
            layout.addWidget(box)
        self.run_label = QLabel("")
        self.run_label.setWordWrap(True)
        layout.addWidget(self.run_label)
        self._show_run()
        layout.addStretch(1)
        self.scroll.setWidget(body)

    def _editor(self, p: Param, value: Any) -> QWidget:
        name = p.name
        if p.kind == "bool":
            w = QCheckBox()
            w.setChecked(bool(value))
            w.toggled.connect(lambda v, n=name: self._set(n, bool(v), merge=False))
            return w
        if p.kind == "choice":
            w = QComboBox()
            w.addItems(list(p.choices))
            w.setCurrentText(str(value))
            w.currentTextChanged.connect(lambda v, n=name: self._set(n, v, merge=False))
            return w
        if p.kind == "int":
            w = QSpinBox()
            w.setRange(int(max(p.minimum if p.minimum is not None else -2**31, -2**31)),
                       int(min(p.maximum if p.maximum is not None else 2**31 - 1, 2**31 - 1)))
            if p.unit:
                w.setSuffix(f" {p.unit}")
            w.setValue(int(value))
            w.setKeyboardTracking(False)
            w.valueChanged.connect(lambda v, n=name: self._set(n, int(v)))
            w.editingFinished.connect(lambda n=name: self._end_session(n))
            return w
        if p.kind == "float":
            return self._float_spin(p, name, value)
        if p.kind == "floats" and p.length in (3, 9):
            w = QWidget()
            grid = QGridLayout(w)
            grid.setContentsMargins(0, 0, 0, 0)
            grid.setSpacing(2)
            spins = []
            cols = 3
            for k, v in enumerate(value):
                s = self._bare_spin(p)
                s.setValue(float(v))
                s.valueChanged.connect(lambda v, n=name, i=k: self._float_item_changed(n, i, float(v)))
                s.editingFinished.connect(lambda n=name: self._end_session(n))
                grid.addWidget(s, k // cols, k % cols)
                spins.append(s)
            w.spins = spins
            return w
        if p.kind == "floats":
            w = QLineEdit(", ".join(f"{v:g}" for v in value))
            w.editingFinished.connect(lambda n=name, e=w: self._floats_text(n, e))
            return w
        # str and path
        w = QWidget()
        row = QHBoxLayout(w)
        row.setContentsMargins(0, 0, 0, 0)
        edit = QLineEdit(str(value))
        edit.editingFinished.connect(lambda n=name, e=edit: self._text_changed(n, e))
        row.addWidget(edit, 1)
        w.edit = edit
        if p.kind == "path":
            b = QPushButton("…")
            b.setFixedWidth(28)
            b.setStyleSheet("padding: 2px;")
            b.setToolTip("Choose a file")
            b.clicked.connect(lambda _=False, n=name, e=edit: self._browse(n, e))
            row.addWidget(b)
        return w

    def _bare_spin(self, p: Param) -> QDoubleSpinBox:
        s = QDoubleSpinBox()
        s.setDecimals(6 if p.kind == "floats" else 4)
        s.setRange(p.minimum if p.minimum is not None else -FLOAT_LIMIT, p.maximum if p.maximum is not None else FLOAT_LIMIT)
        s.setSingleStep(_spin_step(p))
        if p.unit:
            s.setSuffix(f" {p.unit}")
        s.setKeyboardTracking(False)
        return s

    def _float_spin(self, p: Param, name: str, value: Any) -> QDoubleSpinBox:
        s = self._bare_spin(p)
        s.setValue(float(value))
        s.valueChanged.connect(lambda v, n=name: self._set(n, float(v)))
        s.editingFinished.connect(lambda n=name: self._end_session(n))
        return s

    # ------------------------------------------------------------- edits
    def _end_session(self, name: str) -> None:
        self._session[name] = next(self._sessions)

    def _set(self, name: str, value: Any, merge: bool = True) -> None:
        if self.node_id is None:
            return
        if self.doc.graph.nodes[self.node_id].params.get(name) == value:
            return
        key = ("prop", self.node_id, name, self._session.setdefault(name, next(self._sessions))) if merge else None
        if not self.doc.execute(SetParamsCommand(self.doc.graph, self.node_id, {name: value}, merge_key=key)):
            self._refresh_values()

    def _float_item_changed(self, name: str, index: int, value: float) -> None:
        # only the edited element changes: the others keep their full
        # precision (the spin boxes show a rounded value)
        values = list(self.doc.graph.nodes[self.node_id].params[name])
        values[index] = value
        self._set(name, values)

    def _floats_text(self, name: str, edit: QLineEdit) -> None:
        try:
            values = [float(x) for x in edit.text().replace(";", ",").split(",") if x.strip()]
        except ValueError:
            self.doc.refused.emit(f"Set {self.node_id}.{name}", f"node '{self.node_id}' parameter '{name}': "
                                  f"expected numbers separated by commas, got {edit.text()!r}")
            self._refresh_values()
            return
        self._set(name, values, merge=False)

    def _text_changed(self, name: str, edit: QLineEdit) -> None:
        p = self.editors[name][0]
        value = edit.text()
        if self.node_id is None or self.doc.graph.nodes[self.node_id].params.get(name) == value:
            return
        if p.kind == "path" and value and self.path_check is not None \
                and not self.path_check(self.node_id, name, value):
            self._refresh_values()
            return
        self._set(name, value, merge=False)

    def _browse(self, name: str, edit: QLineEdit) -> None:
        title = f"{self.node_id}.{name}"
        if self.doc.graph.nodes[self.node_id].schema.output_node:
            path, _ = QFileDialog.getSaveFileName(self, title, edit.text())
        else:
            path, _ = QFileDialog.getOpenFileName(self, title, edit.text())
        if path:
            edit.setText(path)
            self._text_changed(name, edit)

    def _bypass_toggled(self, on: bool) -> None:
        if self.node_id is not None and self.doc.graph.nodes[self.node_id].bypass != on:
            self.doc.execute(SetBypassCommand(self.doc.graph, {self.node_id: on}))

    # ------------------------------------------------------------- updates
    def _on_event(self, event) -> None:
        if self.node_id is None:
            return
        if event.kind == "node_removed" and event.node_id == self.node_id:
            self.show_node(None)
        elif event.node_id == self.node_id and event.kind in ("override_changed", "node_added"):
            self.show_node(self.node_id)
        elif event.node_id == self.node_id and event.kind == "param_changed":
            self._refresh_values(event.detail.get("param"))     # a drag sets x, y, yaw: one editor each
        elif event.node_id == self.node_id and event.kind == "bypass_changed":
            self._refresh_values()
        elif (event.kind == "keys_changed" and event.node_id == self.node_id) or event.kind == "frame_changed":
            self._refresh_keys()

    def _refresh_keys(self) -> None:
        """Mark the labels of animated parameters (on a key at the current frame, or between keys)."""
        graph = self.doc.graph
        animated = graph.animation.get(self.node_id, {}) if self.node_id else {}
        for name, label in self.labels.items():
            try:
                label.text()
            except RuntimeError:
                return
            keys = animated.get(name)
            if not keys:
                label.setText(name)
                label.setStyleSheet("")
                label.setToolTip(self.editors[name][0].description)
                continue
            on_key = graph.frame is not None and any(k.frame == graph.frame for k in keys)
            label.setText(("◆ " if on_key else "◇ ") + name)
            label.setStyleSheet(ON_KEY_STYLE if on_key else ANIMATED_STYLE)
            label.setToolTip(f"{self.editors[name][0].description}\nanimated: {len(keys)} key"
                             f"{'s' if len(keys) != 1 else ''}; the value at frame {graph.frame}; "
                             f"an edit keys it at this frame")

    def _refresh_values(self, only: str | None = None) -> None:
        """Show the node's values in the editors: all of them, or only parameter ``only``'s."""
        if self.node_id is None or self.node_id not in self.doc.graph.nodes:
            return
        node = self.doc.graph.nodes[self.node_id]
        if self.bypass is not None and only is None:
            self.bypass.blockSignals(True)
            self.bypass.setChecked(node.bypass)
            self.bypass.blockSignals(False)
        for name, (p, w) in self.editors.items():
            if only is not None and name != only:
                continue
            v = node.params.get(name)
            widgets = getattr(w, "spins", None) or [getattr(w, "edit", None) or w]
            for x in widgets:
                x.blockSignals(True)
            try:
                if p.kind == "bool":
                    w.setChecked(bool(v))
                elif p.kind == "choice":
                    w.setCurrentText(str(v))
                elif p.kind in ("int", "float"):
                    w.setValue(v)
                elif p.kind == "floats" and hasattr(w, "spins"):
                    for s, x in zip(w.spins, v):
                        s.setValue(float(x))
                elif p.kind == "floats":
                    w.setText(", ".join(f"{x:g}" for x in v))
                else:
                    w.edit.setText(str(v))
            finally:
                for x in widgets:
                    x.blockSignals(False)

    def set_preview(self, value) -> None:
        """Show SH lighting (9,) or (9, 3) of the selected node (None: nothing yet)."""
        self._preview_value = value
        label = getattr(self, "preview", None)
        if label is None:
            return
        try:
            label.text()
        except RuntimeError:
            return
        if value is None:
            label.setText("(lighting not evaluated yet)")
            label.setPixmap(QPixmap())
            return
        from .display import sh_preview
        rgb = np.ascontiguousarray(sh_preview(value, 96))
        h, w = rgb.shape[:2]
        label.setPixmap(QPixmap.fromImage(QImage(rgb.data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()))

    def set_run(self, run: NodeRun | None, error: str | None) -> None:
        """The selected node's last run (time, cache, notes, error)."""
        self.run, self.error = run, error
        self._show_run()

    def _show_run(self) -> None:
        if not hasattr(self, "run_label") or self.node_id is None:
            return
        try:
            label = self.run_label
            label.text()
        except RuntimeError:
            return
        parts = []
        if self.error:
            parts.append(f"<span style='color:#ff6a5a'>⚠ {self.error}</span>")
        elif self.run is not None:
            parts.append("came from the cache" if self.run.cached else f"ran in {self.run.time_ms:.1f} ms")
            parts += [f"<span style='color:#aaa'>note: {n}</span>" for n in self.run.notes]
        label.setText("<br>".join(parts))
