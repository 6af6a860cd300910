"""The main window: viewer, node graph, properties, layer inspector, object
library, history, dataset and training, all in docks; menus and shortcuts
as compositors expect; status bar with per-stage milliseconds and frames
per second; drag and drop of photos, objects and graph files.

Every failure the user can cause is shown in a message box naming the file
or node and the reason, and leaves the open work as it was: files are read
and checked *before* anything in the graph changes.
"""
from __future__ import annotations

import json
import time
from collections import deque
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (QApplication, QDockWidget, QFileDialog, QInputDialog, QLabel, QMainWindow, QMenu,
                               QMessageBox, QTabBar, QTabWidget, QUndoView, QWidget)

from nodes.graph import Override
from nodes.graph_file import graph_from_dict, load_graph
from nodes.overrides import load_override
from nodes.paths import resolve_path
from nodes.types import PortType
from renderer.errors import InputError, NeucompError
from resources import RESOURCES_DIR

from . import scene
from .autosave import Autosaver, discard
from .commands import SetOverrideCommand, SetParamsCommand
from .dataset_tab import DatasetTab
from .display import layer_array, to_rgb8
from .document import Document
from .errors_ui import report, show_error
from .evaluation import EvalResult, EvalService
from .jobs import NodeProgressRelay, NodeProgressStrip
from .layers_panel import LayersPanel
from .library_panel import LibraryPanel
from .mask_painter import MaskPainter
from .node_editor import NodeEditor
from .object_actions import ObjectActions
from .placement import PlacementController
from .properties import PropertiesPanel
from .settings import add_recent_file, logger, recent_files, setting_bool, settings
from .training_tab import TrainingTab
from .viewer import ViewerPanel

DEFAULT_GRAPH = RESOURCES_DIR / "graphs" / "default.json"
RAW_GRAPH = RESOURCES_DIR / "graphs" / "raw.json"
DEMO_DIR = RESOURCES_DIR / "demo"
#: Drag frames are evaluated at 1/DRAG_PROXY of the photo's resolution when
#: View > Proxy While Dragging is on (the network grid does not change).
DRAG_PROXY = 2
DEMO_OBJECT = "$RESOURCES/objects/teapot.ply"
PHOTO_FILTER = "Images (*.png *.jpg *.jpeg *.tif *.tiff *.exr *.hdr)"
OBJECT_FILTER = "Objects (*.obj *.ply *.stl *.off *.glb *.gltf)"
GRAPH_FILTER = "Neucomp graphs (*.json)"


def demo_graph() -> Path:
    """The bundled graph the demo opens: ``default.json``, or ``raw.json``
    (the PRT renderer without networks) while the default has no object."""
    for path in (DEFAULT_GRAPH, RAW_GRAPH):
        try:
            if path.exists() and scene.object_node(load_graph(path)) is not None:
                return path
        except NeucompError:
            continue
    return DEFAULT_GRAPH


class MainWindow(QMainWindow):
    """The compositor.  ``autosave=False`` leaves out the session file (bench)."""

    def __init__(self, *, autosave: bool = True) -> None:
        super().__init__()
        self.setObjectName("neucompMain")
        self.setAcceptDrops(True)
        self.setDockNestingEnabled(True)
        self.resize(1600, 960)
        self.doc = Document(parent=self)
        self.view_target: tuple[str, str] | None = None
        self.dragging = False
        self._drag_frames = 0
        self.proxy_while_dragging = setting_bool("proxy_while_dragging", True)
        self._frame_times: deque[float] = deque(maxlen=60)
        self._badges_at = 0.0
        self.last_result: EvalResult | None = None
        self.exported: str | None = None   # the last file an export wrote
        self.placement = PlacementController(self.doc, self._drag_state, self._evaluated_object)
        self.service = EvalService(self.doc.copy_graph, self)
        self.service.result_ready.connect(self._show_result)
        self.editor = NodeEditor(self.doc)
        self.viewer = ViewerPanel(self.placement)
        self.props = PropertiesPanel(self.doc)
        self.layers = LayersPanel(self.doc)
        self.library = LibraryPanel()
        self.history = QUndoView(self.doc.undo_stack)
        self.history.setEmptyLabel("<opened>")
        self.dataset_tab = DatasetTab()
        self.training_tab = TrainingTab()
        self._build_docks()
        self._build_menus()
        self._build_status()
        self.progress_relay = NodeProgressRelay(self)
        self.progress_relay.progress.connect(self.node_progress.show_event)
        self.doc.graph_event.connect(self._graph_event)
        self.doc.graph_replaced.connect(self._graph_replaced)
        self.doc.modified_changed.connect(self._update_title)
        self.doc.path_changed.connect(self._update_title)
        self.doc.refused.connect(lambda title, message: show_error(self, title, message))
        self.editor.selection_changed.connect(self._selection_changed)
        self.editor.view_port.connect(self.view_port)
        self.editor.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        self.layers.view_requested.connect(self.view_port)
        self.layers.override_requested.connect(self.override_action)
        self.props.override_requested.connect(self.override_action)
        self.props.pin_requested.connect(self.pin_lighting)
        self.props.path_check = self.check_path_param
        self.viewer.back_to_composite.connect(self.view_default)
        self.viewer.files_dropped.connect(self.open_files)
        self.viewer.canvas.hover.connect(self.pixel_label.setText)
        self.viewer.canvas.object_grabbed.connect(self.editor.follow)
        self.viewer.canvas.status_hint.connect(self._viewer_hint)
        self.library.object_chosen.connect(lambda p: self.import_object(p))
        self.dataset_tab.about_to_start.connect(lambda: self.autosave_now("dataset job"))
        self.training_tab.about_to_start.connect(lambda: self.autosave_now("training job"))
        self.training_tab.swap_models.connect(self.swap_models)
        self.autosaver = Autosaver(self.doc, self.scene_state, self) if autosave else None
        self.doc.modified_changed.connect(self._modified_changed)
        self._restore_layout()
        self._graph_replaced()

    # ================================================================ layout
    def _dock(self, title: str, widget: QWidget, name: str, area=None) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(name)
        dock.setWidget(widget)
        dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable
                         | QDockWidget.DockWidgetFeature.DockWidgetFloatable
                         | QDockWidget.DockWidgetFeature.DockWidgetClosable)
        if area is not None:
            self.addDockWidget(area, dock)
        return dock

    def _build_docks(self) -> None:
        # A central widget of no height, not none: with no central widget each
        # relayout of the window (a result, a status text, restoreState) moved
        # the right dock column's separator by its width, so the Properties
        # column grew every time the layout was rebuilt.
        centre = QWidget()
        centre.setMaximumHeight(0)
        self.setCentralWidget(centre)
        self.setTabPosition(Qt.DockWidgetArea.AllDockWidgetAreas, QTabWidget.TabPosition.North)
        top, bottom, right = (Qt.DockWidgetArea.TopDockWidgetArea, Qt.DockWidgetArea.BottomDockWidgetArea,
                              Qt.DockWidgetArea.RightDockWidgetArea)
        self.setCorner(Qt.Corner.BottomRightCorner, Qt.DockWidgetArea.RightDockWidgetArea)
        self.setCorner(Qt.Corner.TopRightCorner, Qt.DockWidgetArea.RightDockWidgetArea)
        self.viewer_dock = self._dock("Viewer", self.viewer, "viewerDock", top)
        self.dataset_dock = self._dock("Dataset", self.dataset_tab, "datasetDock")
        self.training_dock = self._dock("Training", self.training_tab, "trainingDock")
        self.tabifyDockWidget(self.viewer_dock, self.dataset_dock)
        self.tabifyDockWidget(self.dataset_dock, self.training_dock)
        for dock in (self.viewer_dock, self.dataset_dock, self.training_dock):
            dock.setTitleBarWidget(QWidget())  # the tabs name them, as panes in Nuke
        self.editor_dock = self._dock("Node Graph", self.editor, "nodeGraphDock", bottom)
        self.props_dock = self._dock("Properties", self.props, "propertiesDock", right)
        self.layers_dock = self._dock("Layers", self.layers, "layersDock")
        self.library_dock = self._dock("Objects", self.library, "libraryDock")
        self.history_dock = self._dock("History", self.history, "historyDock")
        self.addDockWidget(right, self.layers_dock, Qt.Orientation.Vertical)
        self.tabifyDockWidget(self.layers_dock, self.library_dock)
        self.tabifyDockWidget(self.layers_dock, self.history_dock)
        self.layers_dock.raise_()
        self.viewer_dock.raise_()
        QTimer.singleShot(0, self._hide_stale_tab_bars)
        self.resizeDocks([self.viewer_dock, self.editor_dock], [580, 360], Qt.Orientation.Vertical)
        self.resizeDocks([self.props_dock], [400], Qt.Orientation.Horizontal)
        self.resizeDocks([self.props_dock, self.layers_dock], [430, 500], Qt.Orientation.Vertical)

    def _hide_stale_tab_bars(self) -> None:
        # Qt 6.12 leaves the tab bar of an intermediate tabification step
        # visible when a second dock area is tabified (checked on a bare
        # QMainWindow): a dock is in one tab group only, so of two bars that
        # share a tab, the one with fewer tabs is stale.
        bars = [b for b in self.findChildren(QTabBar) if b.parent() is self and b.isVisible()]
        tabs = {b: {b.tabText(i) for i in range(b.count())} for b in bars}
        for b in bars:
            if any(o is not b and tabs[b] & tabs[o] and (len(tabs[o]) > len(tabs[b]) or
                                                         (len(tabs[o]) == len(tabs[b]) and id(o) < id(b)))
                   for o in bars):
                b.hide()

    def showEvent(self, event) -> None:  # noqa: N802
        super().showEvent(event)
        QTimer.singleShot(0, self._hide_stale_tab_bars)

    def _action(self, menu: QMenu, text: str, slot, shortcut=None, tip: str = "") -> QAction:
        act = QAction(text, self)
        if shortcut is not None:
            act.setShortcuts(shortcut if isinstance(shortcut, list) else [QKeySequence(shortcut)])
        if tip:
            act.setStatusTip(tip)
        act.triggered.connect(lambda _=False: slot())
        menu.addAction(act)
        return act

    def _build_menus(self) -> None:
        bar = self.menuBar()
        f = bar.addMenu("&File")
        self._action(f, "&New", self.new_graph, QKeySequence.StandardKey.New, "A new graph from the default template")
        self._action(f, "&Open Graph…", self.open_graph_dialog, QKeySequence.StandardKey.Open)
        self.recent_menu = f.addMenu("Open &Recent")
        self.recent_menu.aboutToShow.connect(self._fill_recent)
        f.addSeparator()
        self._action(f, "Open &Photo…", self.open_photo_dialog, "Ctrl+Shift+O", "Load a photo into the photo node")
        self._action(f, "Import &Object…", self.import_object_dialog, "Ctrl+I", "Put an object file into the object node")
        f.addSeparator()
        self._action(f, "&Save", self.save, QKeySequence.StandardKey.Save)
        self._action(f, "Save &As…", self.save_as, QKeySequence.StandardKey.SaveAs)
        f.addSeparator()
        self._action(f, "&Export Composite…", self.export_composite, "Ctrl+E")
        self._action(f, "Export &Layer Stack (EXR)…", self.export_stack, "Ctrl+Shift+E")
        f.addSeparator()
        self._action(f, "&Quit", self.close, QKeySequence.StandardKey.Quit)
        e = bar.addMenu("&Edit")
        undo = self.doc.undo_stack.createUndoAction(self, "&Undo")
        undo.setShortcuts([QKeySequence.StandardKey.Undo])
        redo = self.doc.undo_stack.createRedoAction(self, "&Redo")
        redo.setShortcuts([QKeySequence("Ctrl+Shift+Z"), QKeySequence("Ctrl+Y")])
        e.addAction(undo)
        e.addAction(redo)
        self.undo_action, self.redo_action = undo, redo
        e.addSeparator()
        for key in ("add", "duplicate", "bypass", "delete", "select_all", "frame"):
            e.addAction(self.editor.actions_[key])
        self.object_actions = ObjectActions(self)
        self.object_actions.build(bar.addMenu("&Object"))
        v = bar.addMenu("&View")
        self._action(v, "Show &Composite", self.view_default, "Ctrl+1")
        self._action(v, "&Fit Viewer", self.viewer.canvas.fit)
        self._action(v, "Actual &Pixels", self.viewer.canvas.one_to_one)
        self._action(v, "Reset &Exposure", lambda: self.viewer.exposure.setValue(0.0), "Ctrl+0")
        self._action(v, "Toggle False &Colour", self.viewer.false_colour.toggle, "Ctrl+Shift+F")
        proxy = QAction("&Proxy While Dragging (Half Resolution)", self)
        proxy.setCheckable(True)
        proxy.setChecked(self.proxy_while_dragging)
        proxy.setToolTip("While an object or the horizon is dragged, evaluate the graph at half the photo's "
                         "resolution (as Nuke's proxy mode); the full-resolution frame follows on release")
        proxy.setShortcut(QKeySequence("Ctrl+P"))           # Nuke's proxy toggle
        proxy.toggled.connect(self.set_proxy_while_dragging)
        v.addAction(proxy)
        self.proxy_action = proxy
        v.addSeparator()
        for dock in (self.viewer_dock, self.editor_dock, self.props_dock, self.layers_dock, self.library_dock,
                     self.history_dock, self.dataset_dock, self.training_dock):
            v.addAction(dock.toggleViewAction())
        h = bar.addMenu("&Help")
        self._action(h, "&Shortcuts", self._show_shortcuts, "F1")
        self._action(h, "&About Neucomp", self._about)

    def _build_status(self) -> None:
        sb = self.statusBar()
        self.stage_label = QLabel("")
        self.stage_label.setObjectName("dim")
        self.stage_label.setMaximumWidth(760)
        self.stage_label.setMinimumWidth(40)
        self.fps_label = QLabel("")
        self.size_label = QLabel("")
        self.pixel_label = QLabel("")
        self.pixel_label.setObjectName("dim")
        # an object's PRT precomputation: progress and Cancel (app/jobs.py)
        self.node_progress = NodeProgressStrip()
        sb.addPermanentWidget(self.node_progress)
        sb.addPermanentWidget(self.pixel_label)
        sb.addPermanentWidget(self.stage_label)
        sb.addPermanentWidget(self.size_label)
        sb.addPermanentWidget(self.fps_label)

    def _restore_layout(self) -> None:
        s = settings()
        state = s.value("window_state")
        geometry = s.value("window_geometry")
        if geometry is not None:
            self.restoreGeometry(geometry)
        if state is not None:
            self.restoreState(state)

    def _modified_changed(self, modified: bool) -> None:
        if not modified and self.autosaver is not None:
            self.autosaver.clear()   # saved, or undone back to the file: nothing to recover

    # ================================================================ titles
    def _update_title(self, *_) -> None:
        self.setWindowTitle(f"{self.doc.display_name()}[*] — Neucomp")
        self.setWindowModified(self.doc.is_modified())

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        files = recent_files()
        if not files:
            self.recent_menu.addAction("(none)").setEnabled(False)
        for k, path in enumerate(files):
            act = self.recent_menu.addAction(f"&{k + 1}  {Path(path).name}", lambda p=path: self.open_files([p]))
            act.setStatusTip(path)

    def _show_shortcuts(self) -> None:
        QMessageBox.information(self, "Shortcuts", (
            "Node graph: Tab / Shift+A add node · F frame all · D disable (bypass) · Delete remove · "
            "Ctrl+D duplicate · drag from a port to link · drag a connected input to move its link · "
            "click an output port to view it · middle-drag / Alt-drag pan · wheel zoom\n\n"
            "Viewer: click an object to select it · click the floor to move the selected object there · "
            "drag to slide (it stops against other objects, and climbs onto one the cursor is on) · "
            "Ctrl-drag rotate · Shift-drag scale · "
            "drag the horizon to set the pitch · wheel zoom · middle-drag pan · F fit · H 1:1 · "
            "Ctrl+D duplicate object · Delete delete object · drop a mesh file to add an object\n\n"
            "Ctrl+Z undo · Ctrl+Shift+Z redo · Ctrl+S save · Ctrl+O open graph · Ctrl+Shift+O open photo · "
            "Ctrl+I import object · Ctrl+Shift+A add object · Ctrl+E export composite · "
            "Ctrl+Shift+E export layer stack · Ctrl+1 composite · "
            "Ctrl+P proxy (half resolution) while dragging"))

    def _about(self) -> None:
        QMessageBox.about(self, "About Neucomp", "Neucomp 0.1.0 — a node compositor that puts virtual objects "
                          "into photographs with PRT shadows and reflections refined by networks.")

    # ================================================================ documents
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
        cam = scene.camera_node(graph)
        demo_json = DEMO_DIR / "demo.json"
        if cam is not None and demo_json.exists():
            camera = json.loads(demo_json.read_text()).get("camera", {})
            for name in scene.CAMERA_PARAMS:
                if name in camera:
                    graph.set_param(cam, name, float(camera[name]))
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
        if self.doc.graph.nodes[node_id].schema.param("units") is not None:
            values["units"] = "auto"     # a new file: its unit is inferred, not the last file's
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
        when it has one (SPEC layer names), else every image-like output."""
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
        write_layer_stack(path, layers, {"generator": "neucomp gui", "graph": graph_to_dict(graph)},
                          default_layer=default)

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
    def _graph_replaced(self) -> None:
        self.view_target = None
        default = scene.viewer_target(self.doc.graph)
        self.viewer.default_target = default
        self.viewer.canvas.photo_size = None
        self.last_result = None
        self.service.primary = default
        self.service.reset()
        self._update_title()
        self.restore_scene_state(self.doc.graph.ui.get("viewer", {}))
        self.service.schedule(full=True)

    def _graph_event(self, event) -> None:
        if event.kind == "ui_changed":
            return
        if event.kind == "node_removed" and self.view_target and self.view_target[0] == event.node_id:
            self.view_target = None
        default = scene.viewer_target(self.doc.graph)
        self.viewer.default_target = default
        self.service.primary = self.view_target or default
        if self.dragging:
            # The drag's first frame keeps its outputs (the proxy-sized photo
            # and what depends only on it are reused by every later frame).
            first = self._drag_frames == 0
            self._drag_frames += 1
            self.service.schedule(full=False, transient=not first,
                                  proxy=DRAG_PROXY if self.proxy_while_dragging else 1)
        else:
            self.service.schedule(full=True)
        self.viewer.canvas.request_overlay_update()

    def _evaluated_object(self, node_id: str):
        """The prepared object (mesh and PRT) object node ``node_id`` gave in the
        last evaluation, or None: picking never loads a mesh on the GUI thread."""
        res = self.last_result
        value = None if res is None else res.values.get((node_id, "object"))
        return value if hasattr(value, "mesh") else None

    def _drag_state(self, active: bool) -> None:
        self.dragging = active
        self._drag_frames = 0
        if not active:
            self.service.schedule(full=True)

    def set_proxy_while_dragging(self, on: bool) -> None:
        """Evaluate drag frames at 1/:data:`DRAG_PROXY` resolution (a View menu toggle, remembered)."""
        self.proxy_while_dragging = bool(on)
        settings().setValue("proxy_while_dragging", self.proxy_while_dragging)
        if self.proxy_action.isChecked() != self.proxy_while_dragging:
            self.proxy_action.setChecked(self.proxy_while_dragging)

    def view_port(self, node_id: str, port: str) -> None:
        """Show one output port full size in the viewer."""
        target = (node_id, port)
        self.view_target = None if target == scene.viewer_target(self.doc.graph) else target
        self.service.primary = target
        self.viewer_dock.raise_()
        cached = self.last_result.values.get(target) if self.last_result else None
        if cached is not None:
            self.viewer.set_value(target, cached)
        self.service.schedule(full=False)

    def view_default(self) -> None:
        self.view_target = None
        target = scene.viewer_target(self.doc.graph)
        if target is not None:
            self.view_port(*target)

    def _viewer_hint(self, text: str) -> None:
        """The viewer's gesture hint while the pointer is over it ('' : it left)."""
        sb = self.statusBar()
        if text:
            sb.showMessage(text)
        elif sb.currentMessage() == self.viewer.canvas.gesture_hint():
            sb.clearMessage()

    def _selection_changed(self, ids: list[str]) -> None:
        node_id = ids[0] if len(ids) == 1 else None
        if self.placement.select(node_id):
            self.viewer.canvas.request_overlay_update()
        self.props.show_node(node_id)
        if node_id and self.last_result:
            self.props.set_run(self.last_result.runs.get(node_id), self.last_result.failed.get(node_id))
            self.props.set_preview(self._lighting_value(node_id))

    def _show_result(self, res: EvalResult) -> None:
        now = time.perf_counter()
        self._frame_times.append(now)
        if res.full:
            self.last_result = res
        elif self.last_result is not None:
            if res.proxy == 1:      # proxy frames are not the graph's values: not kept
                self.last_result.values.update(res.values)
            self.last_result.runs.update(res.runs)
        else:
            self.last_result = res
        photo = scene.photo_node(self.doc.graph)
        pv = res.values.get((photo, "image")) if photo and res.proxy == 1 else None
        if isinstance(pv, np.ndarray) and pv.ndim == 3:
            self.viewer.canvas.photo_size = (pv.shape[1], pv.shape[0])
        if res.primary == self.service.primary:
            self.viewer.set_value(res.primary, res.value, res.error, proxy=res.proxy)
            a = layer_array(res.value)
            size = f"{a.shape[1]}×{a.shape[0]}" if a is not None else ""
            self.size_label.setText(f"{size} (proxy 1/{res.proxy})" if size and res.proxy > 1 else size)
        # while dragging, the node badges follow at a few hertz (repainting
        # the graph on every frame would cost the viewer frames)
        if res.full or now - self._badges_at > 0.25:
            self._badges_at = now
            self.editor.show_runs(res.runs, res.failed, res.full and res.complete)
        self.layers.show_result(res)
        sel = self.props.node_id
        if sel:
            self.props.set_run(res.runs.get(sel), res.failed.get(sel))
            self.props.set_preview(self._lighting_value(sel))
        self._status(res)

    def _lighting_value(self, node_id: str):
        """The SH lighting a node gave in the last evaluation (RGB when it has it), or None."""
        if self.last_result is None or node_id not in self.doc.graph.nodes:
            return None
        schema = self.doc.graph.nodes[node_id].schema
        for ptype in (PortType.SH_RGB, PortType.SH):
            for port in schema.outputs:
                if port.type == ptype:
                    v = self.last_result.values.get((node_id, port.name))
                    if v is not None:
                        return v
        return None

    def _status(self, res: EvalResult) -> None:
        runs = res.report.runs
        parts = [f"{n} {'◌' if r.cached else ('⚠' if r.error else f'{r.time_ms:.1f}')}" for n, r in runs.items()]
        text = " · ".join(parts) + f"  |  {res.report.total_ms:.1f} ms"
        self.stage_label.setToolTip("milliseconds per node of the last evaluation (◌ from the cache)\n" + text)
        metrics = self.stage_label.fontMetrics()
        self.stage_label.setText(metrics.elidedText(text, Qt.TextElideMode.ElideLeft, self.stage_label.maximumWidth() - 12))
        fps = self.fps()
        self.fps_label.setText(f"{fps:.1f} fps" if fps is not None else "— fps")
        self.fps_label.setToolTip("composites shown per second over the last two seconds (while dragging)")
        if res.error:
            self.statusBar().showMessage("⚠ " + res.error, 10000)

    def fps(self) -> float | None:
        """Frames delivered per second over the last two seconds."""
        recent = [t for t in self._frame_times if t > self._frame_times[-1] - 2.0] if self._frame_times else []
        return (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) >= 3 and recent[-1] > recent[0] else None

    # ================================================================ state
    def scene_state(self) -> dict:
        return {"view_target": list(self.view_target) if self.view_target else None,
                "exposure": self.viewer.exposure.value(), "false_colour": self.viewer.false_colour.isChecked()}

    def restore_scene_state(self, state) -> None:
        if not isinstance(state, dict):
            return
        try:
            self.viewer.exposure.setValue(float(state.get("exposure", 0.0)))
            self.viewer.false_colour.setChecked(bool(state.get("false_colour", False)))
            target = state.get("view_target")
            if isinstance(target, list) and len(target) == 2 and target[0] in self.doc.graph.nodes:
                self.view_target = (str(target[0]), str(target[1]))
                self.service.primary = self.view_target
        except (TypeError, ValueError):
            pass

    def autosave_now(self, reason: str) -> None:
        if self.autosaver is not None:
            self.autosaver.save_now(reason)

    def recover(self, entry: dict) -> bool:
        """Open an autosaved session (marked unsaved, with its file name)."""
        try:
            graph = graph_from_dict(entry["graph"], base_dir=entry.get("base_dir"))
        except NeucompError as exc:
            report(self, "Cannot recover the autosave", exc)
            return False
        self.doc.replace(graph, entry.get("graph_path"), modified=True)
        self.restore_scene_state(entry.get("scene") or {})
        discard(entry)
        self.autosave_now("recovered")
        self.statusBar().showMessage("Recovered the unsaved work of the last session", 8000)
        return True

    # ================================================================ closing
    def closeEvent(self, event) -> None:  # noqa: N802
        if not self.maybe_save():
            event.ignore()
            return
        self.progress_relay.close()
        for job in (self.dataset_tab.job, self.training_tab.job, self.training_tab.export_job):
            if job.running():
                logger().info("stopping a running job at exit")
                job.cancel()
                job.wait(3000)
                if job.running():
                    job.process.kill()
                    job.wait(2000)
        if self.autosaver is not None:
            self.autosaver.close_clean()
        s = settings()
        s.setValue("window_geometry", self.saveGeometry())
        s.setValue("window_state", self.saveState())
        s.sync()
        event.accept()


class _busy:
    """Wait cursor while reading a file on the GUI thread."""

    def __enter__(self):
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        return self

    def __exit__(self, *exc):
        QApplication.restoreOverrideCursor()
        return False
