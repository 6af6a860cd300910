"""Several objects in the app (issue 16): add, duplicate and delete object
nodes from the Object menu, the viewer's shortcuts and file drops.

Each edit is one undo step: :mod:`app.scene` works out the chain edit
(:class:`app.scene.ChainEdit`: nodes to remove, inputs to unlink, nodes to
add, links to make) and it is applied as the existing commands of
:mod:`app.commands` (``RemoveNodesCommand``, ``DisconnectCommand``,
``AddNodesCommand``, ``ConnectCommand``) inside one macro, so undo gives the
graph back byte for byte.

- **Add Object…** (Object menu, Ctrl+Shift+A; or a mesh file dropped on the
  viewer): a new object node for the file, at the end of the scene chain
  (a graph whose render node takes ``object`` + ``placement`` becomes a
  scene chain in the same step); dropped, it stands where the drop's ray
  meets the floor, or, dropped on another object, with its base at that
  object's top above the point dropped on (:func:`renderer.picking.top_at`:
  the new file's own shape is not known before it is evaluated, so a base
  that is not flat may sink into the top a little); otherwise where the ray
  through the photo's centre column, three quarters down, meets the floor.
- **Duplicate Object** (Ctrl+D in the viewer): a copy of the selected object
  beside it, one footprint width (plus 20 mm) to its right (+X), set down
  there from above (:func:`renderer.picking.rest_height`).
- **Delete Object** (Delete / Backspace in the viewer): the selected object;
  its neighbours in the chain are linked to each other.
- **Add Real Box** (Object menu): a Real Box node (a real box in the photo that
  takes the objects' shadows and hides them, :mod:`renderer.real_boxes`) at the end
  of the scene chain, beside the selected object (to its right) or where an object
  would be added; the viewer outlines it, and its Properties set its place and size.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, Qt
from PySide6.QtGui import QAction, QKeySequence

from . import scene
from .commands import (AddNodesCommand, ConnectCommand, DisconnectCommand, GraphCommand, NodeSpec,
                       RemoveNodesCommand)

#: gap (mm) between a duplicate's footprint circle and its original's
DUPLICATE_GAP_MM = 20.0
#: where an object added without a drop point stands: this pixel (fractions of the photo)
ADD_AT = (0.5, 0.75)


def chain_commands(graph, edit: scene.ChainEdit, editor=None) -> list[GraphCommand]:
    """The undo commands of one chain edit, in order.  ``editor`` (a
    :class:`app.node_editor.NodeEditor`) moves each new node's position to a
    free spot in the node graph."""
    from nodes.registry import get_schema
    commands: list[GraphCommand] = []
    if edit.remove:
        commands.append(RemoveNodesCommand(graph, edit.remove))
    if edit.unlink:
        commands.append(DisconnectCommand(graph, edit.unlink))
    if edit.add:
        specs = [NodeSpec(n, t, dict(p), animation=dict(edit.animation.get(n, {}))) for n, t, p in edit.add]
        positions = {}
        for n, t, _ in edit.add:
            pos = edit.positions.get(n)
            if pos is None:
                continue
            if editor is not None:
                from .node_items import node_height
                spot = editor.free_spot(QPointF(*pos), node_height(get_schema(t)))
                pos = [spot.x(), spot.y()]
            positions[n] = list(pos)
        commands.append(AddNodesCommand(graph, specs, edit.links, positions, edit.text))
    else:
        commands += [ConnectCommand(graph, *link) for link in edit.links]
    return commands


class ObjectActions:
    """The Object menu's actions for a :class:`app.window.MainWindow`."""

    def __init__(self, window) -> None:
        self.w = window
        self.actions: dict[str, QAction] = {}

    # ------------------------------------------------------------- menu
    def build(self, menu) -> None:
        """Fill ``menu``; Duplicate and Delete are shortcuts of the viewer
        (the node editor has its own Ctrl+D and Delete, for nodes)."""
        for name, text, keys, slot, tip, viewer_only in (
                ("add", "&Add Object…", ["Ctrl+Shift+A"], self.add_dialog,
                 "Add an object file to the scene (a new object node)", False),
                ("duplicate", "&Duplicate Object", ["Ctrl+D"], self.duplicate,
                 "Copy the selected object beside it", True),
                ("delete", "De&lete Object", [QKeySequence.StandardKey.Delete, "Backspace"], self.delete,
                 "Remove the selected object from the scene", True),
                ("real_box", "Add &Real Box", [], self.add_real_box,
                 "Mark a real box in the photo: it takes the objects' shadows and hides what stands behind it",
                 False)):
            act = QAction(text, self.w)
            act.setShortcuts([QKeySequence(k) for k in keys])
            act.setStatusTip(tip)
            if viewer_only:
                act.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
                self.w.viewer.addAction(act)
            act.triggered.connect(lambda _=False, f=slot: f())
            menu.addAction(act)
            self.actions[name] = act

    # ------------------------------------------------------------- queries
    def can_add(self) -> bool:
        """New object nodes render only in a graph with a PRT Render node."""
        return scene.render_node(self.w.doc.graph) is not None

    def _apply(self, edit: scene.ChainEdit) -> bool:
        doc = self.w.doc
        if not doc.macro(edit.text, chain_commands(doc.graph, edit, self.w.editor)):
            return False
        if edit.select is not None:
            self.w.placement.select(edit.select)
            self.w.editor.follow(edit.select)
        self.w.viewer.canvas.request_overlay_update()
        return True

    # ------------------------------------------------------------- actions
    def add_dialog(self) -> None:
        from PySide6.QtWidgets import QFileDialog

        from resources import RESOURCES_DIR

        from .window import OBJECT_FILTER
        path, _ = QFileDialog.getOpenFileName(self.w, "Add object", str(RESOURCES_DIR / "objects"), OBJECT_FILTER)
        if path:
            self.add(path)

    def add(self, path: str | Path, at: tuple[float, float] | None = None) -> bool:
        """Add a new object node for ``path`` (read first: a bad file changes
        nothing), standing where photo pixel ``at`` shows the floor."""
        from .errors_ui import report, show_error
        if not self.can_add():
            show_error(self.w, "Cannot add the object", f"{path}: the graph has no PRT Render node to draw "
                       "a new object (open resources/graphs/default.json or several_objects.json).")
            return False
        self.w.autosave_now("add object")
        try:
            from renderer.objects import load_object

            from .window import _busy
            with _busy():
                load_object(path)
        except Exception as exc:  # noqa: BLE001
            report(self.w, "Cannot add the object", exc)
            return False
        params = {"path": str(Path(path).resolve())}
        params.update(self._floor_position(at))
        edit = scene.add_object(self.w.doc.graph, params, Path(path).stem, f"Add object {Path(path).name}")
        return self._apply(edit)

    def _floor_position(self, at) -> dict:
        """``{"x", "y"}`` of photo pixel ``at`` (default :data:`ADD_AT`) on the floor, with
        ``"z"`` on an object it shows, or {} (no camera, no photo, above the horizon)."""
        size = self.w.viewer.canvas.geometry_size()
        pl = self.w.placement
        if size is None or pl.camera() is None:
            return {}
        if at is None:
            at = (ADD_AT[0] * size[0], ADD_AT[1] * size[1])
        pl.size = size
        hit = pl.pick(at[0], at[1], *size)
        if hit is None:
            return {}
        x, y = float(hit.point_world[0]), float(hit.point_world[1])
        out = {"x": round(x, 3), "y": round(y, 3)}
        if hit.kind == "object":
            from renderer.picking import top_at
            # the vertical line 1 mm inside the face that was hit (a side face's line grazes it)
            n = np.asarray(hit.normal[:2], np.float64)
            inward = -n / max(float(np.hypot(*n)), 1e-9) if np.hypot(*n) > 1e-6 else np.zeros(2)
            _, z = top_at(pl.objects(), x + inward[0], y + inward[1])
            out["z"] = round(max(z, float(hit.point_world[2])), 3)
        return out

    def add_real_box(self) -> bool:
        """Add a Real Box node beside the selected object (see the module notes)."""
        from nodes.registry import get_schema
        from renderer import picking
        from .errors_ui import show_error
        if not self.can_add():
            show_error(self.w, "Cannot add a real box", "the graph has no PRT Render node whose shadows a real "
                       "box could take (open resources/graphs/default.json or several_objects.json).")
            return False
        params = {p.name: p.default for p in get_schema(scene.REAL_BOX_TYPE).params}
        node_id = self.w.placement.object_id()
        original = next((o for o in self.w.placement.objects() if o.name == node_id), None)
        if original is not None:
            p = original.placement
            gap = picking.footprint_radius(original) + DUPLICATE_GAP_MM + 0.5 * float(params["width_mm"])
            params.update({"x": round(float(p.x_mm) + gap, 3), "y": round(float(p.y_mm), 3)})
        else:
            params.update({k: v for k, v in self._floor_position(None).items() if k in ("x", "y")})
        return self._apply(scene.add_real_box(self.w.doc.graph, params))

    def duplicate(self) -> bool:
        """Copy the selected object beside it (see the module notes)."""
        from renderer import picking
        from renderer.multi_object import PlacedObject
        from renderer.placement import Placement
        pl = self.w.placement
        node_id = pl.object_id()
        g = self.w.doc.graph
        if node_id is None or g.nodes[node_id].type != scene.OBJECT_TYPE:
            self.w.statusBar().showMessage("Select an object in the viewer to duplicate it (Ctrl+D)", 6000)
            return False
        changes: dict = {}
        objs = pl.objects()
        original = next((o for o in objs if o.name == node_id), None)
        if original is not None:
            p = original.placement
            r = picking.footprint_radius(original)
            x, y = float(p.x_mm) + 2.0 * r + DUPLICATE_GAP_MM, float(p.y_mm)
            copy = PlacedObject(f"{node_id}__copy", original.object, Placement(x, y, p.yaw_deg, p.scale, 0.0))
            z = picking.rest_height(list(objs) + [copy], copy.name, x, y)
            changes = {"x": round(x, 3), "y": round(y, 3), "z": round(z, 3)}
        return self._apply(scene.duplicate_object(g, node_id, changes))

    def delete(self) -> bool:
        """Remove the selected object (its chain neighbours linked to each other)."""
        node_id = self.w.placement.object_id()
        g = self.w.doc.graph
        if node_id is None or node_id not in scene.object_nodes(g) or g.nodes[node_id].type != scene.OBJECT_TYPE:
            self.w.statusBar().showMessage("Select an object in the viewer to delete it (Delete)", 6000)
            return False
        return self._apply(scene.delete_object(g, node_id))
