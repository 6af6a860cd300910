"""The main window's exports (:class:`ExportActions`, a mixin of
:class:`app.window.MainWindow`): the composite, the layer stack, pinning the lighting.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtWidgets import QFileDialog

from nodes.types import PortType
from renderer.errors import InputError

from . import scene
from .commands import SetParamsCommand
from .errors_ui import report, show_error


class ExportActions:
    """Exports of the window, evaluated on its evaluation service."""

    def export_composite(self, path: str | Path | None = None) -> None:
        target = scene.viewer_target(self.doc.graph)
        if target is None:
            show_error(self, "Cannot export", "The graph has no viewer node, so it has no composite.")
            return
        if path is None:
            path, _ = QFileDialog.getSaveFileName(self, "Export composite", str(self._folder() / "composite.png"),
                                                  "Images (*.png *.jpg *.tif *.exr)")
            if not path:
                return
        path = str(path)

        def done(values, error):
            if error:
                show_error(self, "Cannot export the composite", error)
                return
            try:
                from renderer.image_io import write_image
                write_image(path, np.broadcast_to(values[target], values[target].shape))
            except Exception as exc:  # noqa: BLE001
                report(self, "Cannot export the composite", exc)
                return
            self.statusBar().showMessage(f"Exported {path}", 6000)
            self.exported = path

        self.service.run_task([target], self.doc.copy_graph(), done)

    def export_stack(self, path: str | Path | None = None) -> None:
        """The EXR layer stack: through the graph's Export Layer Stack node
        when it has one (its ``layer_names``: descriptive or the SPEC letters),
        else every image-like output as ``<node>_<port>``."""
        if path is None:
            path, _ = QFileDialog.getSaveFileName(self, "Export layer stack", str(self._folder() / "layers.exr"),
                                                  "OpenEXR (*.exr)")
            if not path:
                return
        path = str(Path(path).resolve())
        graph = self.doc.copy_graph()
        exporters = sorted(i for i, n in graph.nodes.items() if n.type == "export_stack")
        if exporters:
            graph.set_param(exporters[0], "path", path)
            targets = [exporters[0]]
        else:
            targets = [(n, p.name) for n in graph.topological_order() for p in graph.nodes[n].schema.outputs
                       if graph.nodes[n].schema.cacheable and p.type in (PortType.IMAGE, PortType.MASK, PortType.FEATURES)]
        result_port = scene.viewer_target(graph)

        def done(values, error):
            if error:
                show_error(self, "Cannot export the layer stack", error)
                return
            if not exporters:
                try:
                    self._write_stack(path, values, result_port, graph)
                except Exception as exc:  # noqa: BLE001
                    report(self, "Cannot export the layer stack", exc)
                    return
            self.statusBar().showMessage(f"Exported {path}", 6000)
            self.exported = path

        self.service.run_task(targets, graph, done)

    @staticmethod
    def _write_stack(path: str, values: dict, result_port, graph) -> None:
        from nodes.graph_file import graph_to_dict
        from renderer.layer_stack import write_layer_stack
        arrays = {f"{n}_{p}": v for (n, p), v in values.items() if isinstance(v, np.ndarray) and v.ndim == 3}
        if not arrays:
            raise InputError("nothing to export: the graph has no image outputs")
        full = max((a.shape[:2] for a in arrays.values()), key=lambda s: s[0] * s[1])
        layers = {}
        for name, a in arrays.items():
            if a.shape[:2] == full:
                layers[name] = a
            elif a.shape[:2] == (1, 1):
                layers[name] = np.ascontiguousarray(np.broadcast_to(a, full + a.shape[2:]), np.float32)
        default = None
        if result_port is not None and result_port in values:
            layers["composite"] = values[result_port]
            default = "composite"
        # half float where the values allow it, as the Export Layer Stack node's default
        write_layer_stack(path, layers, {"generator": "neucomp gui", "graph": graph_to_dict(graph)},
                          default_layer=default, precision="auto")

    def pin_lighting(self, node_id: str) -> None:
        """Freeze what an SH Lighting node gives now into its coefficients
        (mode 'coefficients', yaw 0, intensity 1): one undoable edit.  Its
        colour goes to ``coefficients_rgb`` (emptied for a grey lighting)."""
        target, target_rgb = (node_id, "sh"), (node_id, "sh_rgb")

        def done(values, error):
            if error:
                show_error(self, "Cannot pin the lighting", error)
                return
            sh = np.asarray(values[target], dtype=np.float64).reshape(-1)
            rgb = np.asarray(values[target_rgb], dtype=np.float64).reshape(9, 3)
            grey = np.array_equal(rgb, sh[:, None] * np.ones(3))
            self.doc.execute(SetParamsCommand(self.doc.graph, node_id, {
                "mode": "coefficients", "coefficients": [float(x) for x in sh],
                "coefficients_rgb": [] if grey else [float(x) for x in rgb.reshape(-1)],
                "yaw_deg": 0.0, "intensity": 1.0}, f"Pin {node_id} lighting"))
            self.statusBar().showMessage(f"{node_id}: lighting pinned as coefficients", 6000)

        self.service.run_task([target, target_rgb], self.doc.copy_graph(), done)

    # ================================================================ overrides
