"""The main window's files (:class:`FileActions`, a mixin of
:class:`app.window.MainWindow`): templates and the demo, open and save graphs, photos,
objects, drag and drop.  Files are read and checked before anything in the graph changes.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtWidgets import QFileDialog, QMessageBox

from nodes.graph_file import load_graph
from nodes.paths import resolve_path
from renderer.errors import InputError, NeucompError
from resources import RESOURCES_DIR

from . import scene
from .commands import SetParamsCommand
from .errors_ui import report, show_error
from .settings import add_recent_file
from .window_common import (DEFAULT_GRAPH, DEMO_OBJECT, GRAPH_FILTER, OBJECT_FILTER, PHOTO_FILTER,
                            _busy, demo_graph)


class FileActions:
    """Graph, photo and object files of the window (uses its ``doc``, ``evaluator`` and panels)."""

    def load_template(self, path: str | Path | None = None, *, demo: bool = False) -> bool:
        """Open a bundled graph as a new, untitled document (its relative
        paths resolve against the working folder, like any unsaved graph).
        ``demo`` also sets the demo photo's camera and places an object
        (with no ``path``: the default graph, or the raw renderer graph while
        the default one has no object node)."""
        if path is None:
            path = demo_graph() if demo else DEFAULT_GRAPH
        try:
            graph = load_graph(path)
        except NeucompError as exc:
            report(self, "Cannot open the template", exc)
            return False
        graph.base_dir = None
        if demo:
            self._prepare_demo(graph)
        self.doc.replace(graph, None)
        if demo:
            obj = scene.object_node(graph)
            if obj is not None:
                self.editor.select([obj])
        return True

    @staticmethod
    def _prepare_demo(graph) -> None:
        photo = scene.photo_node(graph)
        if photo is not None:
            graph.set_param(photo, "path", "$RESOURCES/demo/photo.png")
        scene.use_demo_camera(graph)       # the demo photo's camera is known: manual, not estimated
        obj = scene.object_node(graph)
        if obj is not None:
            params = graph.nodes[obj].params
            if "path" in params and not params["path"]:
                graph.set_param(obj, "path", DEMO_OBJECT)

    def maybe_save(self) -> bool:
        """Before the open work is replaced: ask when it has unsaved changes.
        Returns False when the user cancels."""
        if not self.doc.is_modified():
            return True
        answer = QMessageBox.question(
            self, "Unsaved changes", f"Save the changes to {self.doc.display_name()}?",
            QMessageBox.StandardButton.Save | QMessageBox.StandardButton.Discard | QMessageBox.StandardButton.Cancel,
            QMessageBox.StandardButton.Save)
        if answer == QMessageBox.StandardButton.Save:
            return self.save()
        return answer == QMessageBox.StandardButton.Discard

    def new_graph(self) -> None:
        if self.maybe_save():
            self.load_template()

    def open_graph_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open graph", str(self._folder()), GRAPH_FILTER)
        if path:
            self.open_graph(path)

    def open_graph(self, path: str | Path, *, ask: bool = True) -> bool:
        """Open a graph file; a file that cannot be loaded is reported and the
        open work stays as it was."""
        if ask and not self.maybe_save():
            return False
        try:
            graph = load_graph(path)
        except NeucompError as exc:
            report(self, "Cannot open the graph", exc)
            return False
        except Exception as exc:  # noqa: BLE001
            report(self, "Cannot open the graph", exc)
            return False
        self.doc.replace(graph, path)
        add_recent_file(path)
        self.statusBar().showMessage(f"Opened {path}", 5000)
        return True

    def save(self) -> bool:
        if self.doc.path is None:
            return self.save_as()
        return self._save_to(self.doc.path)

    def save_as(self, path: str | Path | None = None) -> bool:
        if path is None:
            path, _ = QFileDialog.getSaveFileName(self, "Save graph", str(self._folder() / "graph.json"), GRAPH_FILTER)
            if not path:
                return False
            if not path.lower().endswith(".json"):
                path += ".json"
        return self._save_to(Path(path))

    def _save_to(self, path: Path) -> bool:
        try:
            self._carry_masks(Path(path).resolve().parent)
            saved = self.doc.save(path)
        except NeucompError as exc:
            report(self, "Cannot save the graph", exc)
            return False
        except OSError as exc:
            report(self, "Cannot save the graph", exc)
            return False
        add_recent_file(saved)
        self.statusBar().showMessage(f"Saved {saved}", 5000)
        return True

    def _carry_masks(self, folder: Path) -> None:
        """Painted masks are referenced relative to the graph: saving the
        graph into another folder copies them there (atomically)."""
        old = self.doc.graph.base_dir
        if not old or Path(old).resolve() == folder:
            return
        from renderer.atomic import atomic_write_bytes
        for node in self.doc.graph.nodes.values():
            for ov in node.overrides.values():
                if ov.kind == "file" and ov.path and ov.path.endswith(".mask.png") and not Path(ov.path).is_absolute():
                    src = Path(old) / ov.path
                    if src.is_file() and not (folder / ov.path).exists():
                        atomic_write_bytes(folder / ov.path, src.read_bytes())

    def _folder(self) -> Path:
        return self.doc.path.parent if self.doc.path else Path.cwd()

    # ================================================================ photos, objects
    def open_photo_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open photo", str(self._folder()), PHOTO_FILTER)
        if path:
            self.open_photo(path)

    def open_photo(self, path: str | Path) -> bool:
        """Load a photo into the graph's photo node (one undo step); the file
        is read first, so a bad one changes nothing."""
        node_id = scene.photo_node(self.doc.graph)
        if node_id is None:
            show_error(self, "Cannot open the photo", "The graph has no load_image node named 'photo' "
                       "(or a single load_image node) to load the photo into.")
            return False
        self.autosave_now("open photo")
        params = self.doc.graph.nodes[node_id].params
        try:
            from renderer.image_io import read_image
            with _busy():
                read_image(path, max_pixels=int(params.get("max_megapixels", 64.0) * 1_000_000),
                           downscale=bool(params.get("downscale", False)))
        except Exception as exc:  # noqa: BLE001
            report(self, "Cannot open the photo", exc)
            return False
        ok = self.doc.execute(SetParamsCommand(self.doc.graph, node_id, {"path": str(Path(path).resolve())},
                                               f"Open photo {Path(path).name}"))
        if ok:
            add_recent_file(path)
        return ok

    def check_path_param(self, node_id: str, name: str, value: str) -> bool:
        """Before a path parameter is set from the properties panel: the file
        a reading node names must exist and, for photos and objects, load."""
        node = self.doc.graph.nodes[node_id]
        is_object = node.type == scene.OBJECT_TYPE or node_id in scene.object_nodes(self.doc.graph)
        if node.schema.output_node or name not in node.schema.file_params and not (is_object and name == "path"):
            return True
        path = resolve_path(value, self.doc.graph.base_dir)
        try:
            if not Path(path).exists():
                raise InputError(f"{path}: no such file")
            with _busy():
                if node.type == "load_image":
                    from renderer.image_io import read_image
                    read_image(path, max_pixels=int(node.params.get("max_megapixels", 64.0) * 1_000_000),
                               downscale=bool(node.params.get("downscale", False)))
                elif is_object:
                    from renderer.objects import load_object
                    load_object(path)
        except Exception as exc:  # noqa: BLE001
            report(self, f"Cannot use {node_id}.{name}", exc)
            return False
        self.autosave_now(f"set {node_id}.{name}")
        return True

    def import_object_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Import object", str(RESOURCES_DIR / "objects"), OBJECT_FILTER)
        if path:
            self.import_object(path)

    def import_object(self, path: str | Path, at: tuple[float, float] | None = None) -> bool:
        """Put an object file into the object node, the selected one of
        several (placed at photo pixel ``at`` when dropped on the viewer);
        the file is read first."""
        node_id = self.placement.object_id()
        if node_id is None:
            show_error(self, "Cannot import the object",
                       f"{path}: the graph has no object node (a node 'object' with parameters path, x, y) to "
                       "put it in. Open a graph with the PRT renderer (resources/graphs/raw.json when it exists).")
            return False
        self.autosave_now("import object")
        try:
            from renderer.objects import load_object
            with _busy():
                load_object(path)
        except Exception as exc:  # noqa: BLE001
            report(self, "Cannot import the object", exc)
            return False
        values = {"path": str(Path(path).resolve())}
        schema = self.doc.graph.nodes[node_id].schema
        if schema.param("units") is not None:
            values["units"] = "auto"     # a new file: its unit is inferred, not the last file's
        # ... and it stands at its own size, not scaled as the last object was (the demo's
        # teapot is at 2.5: a chair would come out 2.5 times too big).
        for name, own in (("scale", 1.0), ("size_mm", 0.0)):
            if schema.param(name) is not None:
                values[name] = own
        size = self.viewer.canvas.geometry_size()
        if at is not None and size is not None and self.placement.place_at(at[0], at[1], *size, extra=values):
            return True
        return self.doc.execute(SetParamsCommand(self.doc.graph, node_id, values, f"Import {Path(path).name}"))

    def open_files(self, paths: list[str], at=None) -> None:
        """Drag and drop, the command line and recent files: each path by kind."""
        for path in paths:
            kind = scene.classify_file(path)
            if kind == "graph":
                self.open_graph(path)
            elif kind == "photo":
                self.open_photo(path)
            elif kind == "object" and at is not None and self.object_actions.can_add():
                self.object_actions.add(path, at)      # dropped on the viewer: a new object
            elif kind == "object":
                self.import_object(path, at)
            else:
                show_error(self, "Cannot open the file", f"{path}: not a photo ({', '.join(scene.PHOTO_SUFFIXES)}), "
                           f"object ({', '.join(scene.OBJECT_SUFFIXES)}) or graph (.json) file")

    def dragEnterEvent(self, event) -> None:  # noqa: N802
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event) -> None:  # noqa: N802
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        event.acceptProposedAction()
        self.open_files(paths)

    # ================================================================ export
