"""The main window's overrides (:class:`OverrideActions`, a mixin of
:class:`app.window.MainWindow`): a port's value replaced by a file, a constant or a
painted mask, and swapping the networks' models.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtWidgets import QFileDialog, QInputDialog, QMessageBox

from nodes.graph import Override
from nodes.overrides import load_override
from nodes.types import PortType
from renderer.errors import InputError

from . import scene
from .commands import SetOverrideCommand, SetParamsCommand
from .display import layer_array, to_rgb8
from .errors_ui import report, show_error
from .mask_painter import MaskPainter
from .window_common import _busy


class OverrideActions:
    """Overrides of ports and the models folder, each an undoable command."""

    def override_action(self, node_id: str, port: str, kind: str) -> None:
        {"file": self.set_override_file, "constant": self.set_override_constant, "paint": self.paint_mask,
         "clear": self.clear_override}[kind](node_id, port)

    def _port_type(self, node_id: str, port: str) -> PortType:
        return self.doc.graph.nodes[node_id].schema.output(port).type

    def set_override_file(self, node_id: str, port: str, path: str | None = None) -> bool:
        if path is None:
            path, _ = QFileDialog.getOpenFileName(self, f"Override {node_id}.{port}", str(self._folder()),
                                                  "Images and stacks (*.png *.jpg *.jpeg *.tif *.tiff *.exr *.hdr)")
            if not path:
                return False
        ov = Override("file", path=str(Path(path).resolve()))
        return self._apply_override(node_id, port, ov)

    def set_override_constant(self, node_id: str, port: str, values: list[float] | None = None) -> bool:
        ptype = self._port_type(node_id, port)
        if values is None:
            hint = {PortType.IMAGE: "1 or 3 numbers (grey or R, G, B)", PortType.MASK: "1 number",
                    PortType.SH: "9 SH coefficients",
                    PortType.SH_RGB: "27 RGB SH coefficients (c0.R, c0.G, c0.B, c1.R, …)"}.get(ptype, "numbers")
            text, ok = QInputDialog.getText(self, f"Override {node_id}.{port}", f"Constant value: {hint}, linear")
            if not ok:
                return False
            try:
                values = [float(x) for x in text.replace(";", ",").replace(" ", ",").split(",") if x.strip()]
            except ValueError:
                show_error(self, "Cannot override", f"{node_id}.{port}: {text!r} is not a list of numbers")
                return False
        return self._apply_override(node_id, port, Override("constant", value=[float(v) for v in values]))

    def _apply_override(self, node_id: str, port: str, ov: Override) -> bool:
        # read the override first: a file that does not fit changes nothing
        try:
            with _busy():
                load_override(ov, self._port_type(node_id, port), self.doc.graph.base_dir)
        except Exception as exc:  # noqa: BLE001
            report(self, f"Cannot override {node_id}.{port}", exc)
            return False
        return self.doc.execute(SetOverrideCommand(self.doc.graph, node_id, port, ov))

    def clear_override(self, node_id: str, port: str) -> bool:
        if port not in self.doc.graph.nodes[node_id].overrides:
            return False
        return self.doc.execute(SetOverrideCommand(self.doc.graph, node_id, port, None))

    def mask_path(self, node_id: str, port: str) -> Path | None:
        """Where a painted mask of ``node_id.port`` is saved: beside the graph."""
        if self.doc.path is None:
            return None
        return self.doc.path.parent / f"{self.doc.path.stem}.{node_id}.{port}.mask.png"

    def paint_mask(self, node_id: str, port: str, mask: np.ndarray | None = None) -> bool:
        """Paint a mask for a mask port, save it as a PNG beside the graph and
        make it the port's file override.  ``mask`` skips the painter (scripts)."""
        if self._port_type(node_id, port) != PortType.MASK:
            show_error(self, "Cannot paint", f"{node_id}.{port} is not a mask port")
            return False
        if self.doc.path is None:
            QMessageBox.information(self, "Save the graph first",
                                    "A painted mask is saved as a PNG beside the graph file: save the graph first.")
            if not self.save_as():
                return False
        values = self.last_result.values if self.last_result else {}
        current = layer_array(values.get((node_id, port)))
        photo_id = scene.photo_node(self.doc.graph)
        photo = layer_array(values.get((photo_id, "image"))) if photo_id else None
        size = (photo.shape[:2] if photo is not None else
                current.shape[:2] if current is not None and current.shape[:2] != (1, 1) else (720, 1280))
        initial = np.zeros(size, np.float32)
        if current is not None and current.shape[:2] == size:
            initial[...] = current[..., 0]
        elif current is not None and current.shape[:2] == (1, 1):
            initial[...] = float(current[0, 0, 0])
        if mask is None:
            background = to_rgb8(photo) if photo is not None and photo.shape[:2] == size else None
            painter = MaskPainter(f"Paint {node_id}.{port}", initial, background, self)
            if painter.exec() != MaskPainter.DialogCode.Accepted:
                return False
            mask = painter.mask
        mask = np.clip(np.asarray(mask, np.float32), 0.0, 1.0)
        path = self.mask_path(node_id, port)
        try:
            from renderer.image_io import write_image
            write_image(path, mask[..., None], bit_depth=16)
        except Exception as exc:  # noqa: BLE001
            report(self, "Cannot save the painted mask", exc)
            return False
        return self._apply_override(node_id, port, Override("file", path=path.name))

    # ================================================================ models
    def swap_models(self, folder: str) -> bool:
        """Point the graph's network nodes at the ONNX files in ``folder``
        (one undo step): a node whose id or type names the model's stem and
        that has a ``model`` path parameter."""
        files = sorted(Path(folder).glob("*.onnx")) if folder and Path(folder).is_dir() else []
        if not files:
            show_error(self, "Cannot use the models", f"{folder}: no .onnx files there (export first)")
            return False
        g = self.doc.graph
        changes: list[tuple[str, str, str]] = []
        for f in files:
            stem = f.stem.lower()
            for node_id, node in g.nodes.items():
                names = [p.name for p in node.schema.params if p.kind == "path" and "model" in p.name]
                if names and (stem in node_id.lower() or stem in node.type.lower()
                              or node_id.lower() in stem or node.type.lower() in stem):
                    changes.append((node_id, names[0], str(f.resolve())))
        if not changes:
            models = [n for n, node in g.nodes.items() if any("model" in p.name for p in node.schema.params)]
            show_error(self, "Cannot use the models",
                       f"The graph has no network node matching {', '.join(f.name for f in files)} "
                       f"(nodes with a model parameter: {', '.join(models) or 'none'})")
            return False
        self.autosave_now("swap models")
        import onnxruntime
        for _, _, path in changes:
            try:
                with _busy():
                    onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])
            except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own types
                report(self, "Cannot use the models", InputError(f"{path}: not a usable ONNX model ({exc})"))
                return False
        return self.doc.macro("Use new models", [SetParamsCommand(g, n, {p: v}) for n, p, v in changes])

    # ================================================================ graph → views
