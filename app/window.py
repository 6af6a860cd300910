"""The main window: viewer, node graph, properties, layer inspector, object
library, history, dataset and training, all in docks; menus and shortcuts
as compositors expect; status bar with per-stage milliseconds and frames
per second; drag and drop of photos, objects and graph files.

Every failure the user can cause is shown in a message box naming the file
or node and the reason, and leaves the open work as it was: files are read
and checked *before* anything in the graph changes.

Size: the window shell (docks, menus, status, evaluation); its files, exports and overrides are mixins in their own modules.
"""
from __future__ import annotations

import time
from collections import deque
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (QDockWidget, QLabel, QMainWindow, QMenu, QMessageBox, QTabBar, QTabWidget,
                               QUndoView, QWidget)

from nodes.graph_file import graph_from_dict
from nodes.types import PortType
from renderer.errors import NeucompError

from . import scene
from .autosave import Autosaver, discard
from .dataset_tab import DatasetTab
from .display import layer_array
from .document import Document
from .errors_ui import report, show_error
from .evaluation import EvalResult, EvalService
from .jobs import NodeProgressRelay, NodeProgressStrip
from .layers_panel import LayersPanel
from .library_panel import LibraryPanel
from .node_editor import NodeEditor
from .object_actions import ObjectActions
from .placement import PlacementController
from .properties import PropertiesPanel
from .settings import logger, recent_files, setting_bool, settings
from .timeline import Timeline
from .training_tab import TrainingTab
from .viewer import ViewerPanel

from .window_common import (DEFAULT_GRAPH, DEMO_DIR, DEMO_OBJECT, DRAG_PROXY, GRAPH_FILTER, drag_proxy,  # noqa: F401
                            OBJECT_FILTER, PHOTO_FILTER, RAW_GRAPH, _busy, demo_graph)
from .window_exports import ExportActions  # noqa: E402
from .window_files import FileActions  # noqa: E402
from .window_overrides import OverrideActions  # noqa: E402


class MainWindow(FileActions, ExportActions, OverrideActions, QMainWindow):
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
        self._status_at = 0.0
        self.last_result: EvalResult | None = None
        self.exported: str | None = None   # the last file an export wrote
        self._light_evaluated: tuple[np.ndarray, float] | None = None   # see _evaluated_light
        self.placement = PlacementController(self.doc, self._drag_state, self._evaluated_object,
                                             self._evaluated_light)
        self.service = EvalService(self.doc.copy_graph, self)
        self.service.drag_proxy = self._drag_scale
        self.service.result_ready.connect(self._show_result)
        self.service.before_next = lambda: self.viewer.canvas.apply_pending_move()
        self.editor = NodeEditor(self.doc)
        self.viewer = ViewerPanel(self.placement)
        self.props = PropertiesPanel(self.doc)
        self.timeline = Timeline(self.doc)
        self.timeline.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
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
        self.viewer.wipe_changed.connect(self._wipe_changed)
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
        self.timeline_dock = self._dock("Timeline", self.timeline, "timelineDock", bottom)
        self.editor_dock = self._dock("Node Graph", self.editor, "nodeGraphDock")
        self.addDockWidget(bottom, self.editor_dock, Qt.Orientation.Vertical)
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
        self.resizeDocks([self.viewer_dock, self.timeline_dock, self.editor_dock], [580, 40, 320],
                         Qt.Orientation.Vertical)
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
        a = bar.addMenu("&Animation")
        t = self.timeline
        self.timeline_actions = {name: self._action(a, text, slot, keys, tip) for name, text, slot, keys, tip in (
            ("set_key", "Set &Key", t.set_key, "I", "Key the selected node's parameters at the current frame"),
            ("delete_key", "&Delete Key", t.delete_key, "Alt+I", "Delete the selected node's keys at this frame"),
            ("previous_key", "&Previous Key", t.previous_key, "Alt+Left", "Go to the selected node's previous key"),
            ("next_key", "&Next Key", t.next_key, "Alt+Right", "Go to the selected node's next key"),
            ("previous_frame", "Previous &Frame", lambda: t.step(-1), "Left", "One frame back"),
            ("next_frame", "N&ext Frame", lambda: t.step(1), "Right", "One frame on"),
            ("first_frame", "F&irst Frame", t.go_first, "Shift+Left", "The timeline's first frame"),
            ("last_frame", "&Last Frame", t.go_last, "Shift+Right", "The timeline's last frame"),
            ("play", "Play / &Stop", t.toggle_play, "Alt+A", "Play the timeline's frames at 24 fps"))}
        v = bar.addMenu("&View")
        self._action(v, "Show &Composite", self.view_default, "Ctrl+1")
        self._action(v, "&Fit Viewer", self.viewer.canvas.fit)
        self._action(v, "Actual &Pixels", self.viewer.canvas.one_to_one)
        self._action(v, "Reset &Exposure", lambda: self.viewer.exposure.setValue(0.0), "Ctrl+0")
        self._action(v, "Toggle False &Colour", self.viewer.false_colour.toggle, "Ctrl+Shift+F")
        proxy = QAction("&Proxy While Dragging (Half Resolution or Less)", self)
        proxy.setCheckable(True)
        proxy.setChecked(self.proxy_while_dragging)
        proxy.setToolTip("While an object or the horizon is dragged, evaluate the graph at half the photo's "
                         "resolution, or a quarter for a 4K photo (as Nuke's proxy mode); the full-resolution "
                         "frame follows on release")
        proxy.setShortcut(QKeySequence("Ctrl+P"))           # Nuke's proxy toggle
        proxy.toggled.connect(self.set_proxy_while_dragging)
        v.addAction(proxy)
        self.proxy_action = proxy
        v.addSeparator()
        for dock in (self.viewer_dock, self.timeline_dock, self.editor_dock, self.props_dock, self.layers_dock,
                     self.library_dock, self.history_dock, self.dataset_dock, self.training_dock):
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
            "Ctrl+P proxy (half resolution) while dragging\n\n"
            "Timeline: I set key · Alt+I delete key · Left / Right one frame · Alt+Left / Alt+Right previous / "
            "next key · Shift+Left / Shift+Right first / last frame · Alt+A play / stop · an edit of an "
            "animated parameter (Properties, a drag in the viewer) keys it at the current frame"))

    def _about(self) -> None:
        QMessageBox.about(self, "About Neucomp", "Neucomp 0.1.0 — a node compositor that puts virtual objects "
                          "into photographs with PRT shadows and reflections refined by networks.")

    # ================================================================ documents

    def _graph_replaced(self) -> None:
        self.view_target = None
        default = scene.viewer_target(self.doc.graph)
        self.viewer.default_target = default
        self.viewer.canvas.photo_size = None
        self.last_result = None
        self._light_evaluated = None
        self.service.primary = default
        self.service.reset()
        self._update_title()
        self.restore_scene_state(self.doc.graph.ui.get("viewer", {}))
        self.timeline.set_node(self.placement.object_id())
        self.service.schedule(full=True)

    def _graph_event(self, event) -> None:
        if event.kind in ("ui_changed", "keys_changed", "frame_changed"):
            return      # a key edit or a new frame changes parameters: their events follow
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
                                  proxy=self._drag_scale(), drag=True)
        else:
            self.service.schedule(full=True)
        self.viewer.canvas.request_overlay_update()

    def drag_proxy(self) -> int:
        """The proxy scale of drag frames for the photo shown (:func:`app.window_common.drag_proxy`:
        1/2, or less for photos over 2048 pixels on the long side)."""
        return drag_proxy(self.viewer.canvas.photo_size or self.viewer.canvas.image_size())

    def _drag_scale(self) -> int:
        """The proxy scale of this window's drag frames: :meth:`drag_proxy`, or 1 with View >
        Proxy While Dragging off."""
        return self.drag_proxy() if self.proxy_while_dragging else 1

    def _evaluated_object(self, node_id: str):
        """The prepared object (mesh and PRT) object node ``node_id`` gave in the
        last evaluation, or None: picking never loads a mesh on the GUI thread."""
        res = self.last_result
        value = None if res is None else res.values.get((node_id, "object"))
        return value if hasattr(value, "mesh") else None

    def _evaluated_light(self) -> tuple[np.ndarray, float] | None:
        """The light node's SH (9,) in the last evaluation that gave it, and the ``yaw_deg`` it had
        there (the light handle turns from it), or None."""
        return self._light_evaluated

    def _note_light(self, res: EvalResult) -> None:
        light = scene.light_node(self.doc.graph)
        value = res.values.get((light, "sh")) if light is not None else None
        node = res.graph.nodes.get(light) if res.graph is not None and value is not None else None
        if node is not None:
            self._light_evaluated = (np.asarray(value, dtype=np.float64), float(node.params.get("yaw_deg", 0.0)))

    def _drag_state(self, active: bool) -> None:
        self.dragging = active
        self._drag_frames = 0
        if not active:
            self.service.schedule(full=True)

    def set_proxy_while_dragging(self, on: bool) -> None:
        """Evaluate drag frames at a fraction of the resolution, :meth:`drag_proxy` (a View menu
        toggle, remembered)."""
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
        self.timeline.set_node(node_id or self.placement.object_id())
        if node_id and self.last_result:
            self.props.set_run(self.last_result.runs.get(node_id), self.last_result.failed.get(node_id))
            self.props.set_preview(self._lighting_value(node_id))

    def _show_result(self, res: EvalResult) -> None:
        now = time.perf_counter()
        self._frame_times.append(now)
        self._note_light(res)
        if res.full:
            self.last_result = res
            self.service.worker.warm_up()      # the first click's picking, imported while the user looks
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
        if res.full:        # the A/B wipe: every picture port, and the wipe's value
            self.viewer.set_wipe_choices(sorted(f"{n}.{p}" for (n, p), v in self.last_result.values.items()
                                                if layer_array(v) is not None))
            wipe = self.viewer.wipe_target()
            if wipe is not None:
                self.viewer.wipe_value = self.last_result.values.get(wipe)
        if res.primary == self.service.primary:
            self.viewer.set_value(res.primary, res.value, res.error, proxy=res.proxy)
            a = layer_array(res.value)
            size = f"{a.shape[1]}×{a.shape[0]}" if a is not None else ""
            self.size_label.setText(f"{size} (proxy 1/{res.proxy})" if size and res.proxy > 1 else size)
        # while dragging, the node badges, the node's run and the status bar's times follow at a
        # few hertz (repainting and laying them out again on every frame would cost the viewer
        # frames, and figures changing 25 times a second cannot be read)
        if res.full or now - self._badges_at > 0.25:
            self._badges_at = now
            self.editor.show_runs(res.runs, res.failed, res.full and res.complete)
        self.layers.show_result(res)
        if res.full or res.error or now - self._status_at > 0.25:
            self._status_at = now
            sel = self.props.node_id
            if sel:
                self.props.set_run(res.runs.get(sel), res.failed.get(sel))
                self.props.set_preview(self._lighting_value(sel))
            self._status(res)

    def _wipe_changed(self, target) -> None:
        """The viewer's A/B wipe port changed: show its last value (a full evaluation has them all)."""
        value = self.last_result.values.get(target) if (target and self.last_result) else None
        self.viewer.set_wipe_value(value)
        if target is not None and value is None:
            self.service.schedule(full=True)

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
        text = " · ".join(parts) + f"  |  {res.report.total_ms:.1f} ms" + (" (engine process)" if res.remote else "")
        self.stage_label.setToolTip("milliseconds per node of the last evaluation (◌ from the cache; "
                                    "\"engine process\": a drag's proxy frame made in the engine's own "
                                    "process, its time the round trip)\n" + text)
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
