"""Undoable edits: every change the app makes to a graph is one of these
``QUndoCommand`` s, and each calls the engine's API (``Graph.add_node``,
``remove_node``, ``connect``, ``disconnect``, ``set_param``,
``set_override``, ``set_bypass``, ``set_ui``, ``set_keys``, ``set_key``).

An edit of an animated parameter at the current frame keys it there
(auto-key, :class:`SetParamsCommand`); :class:`SetKeysCommand` is the
timeline's key edits (app/timeline_commands.py).

A command is applied once by :meth:`GraphCommand.apply` *before* it is
pushed (so a refused edit raises there, is shown to the user and never
reaches the stack); ``QUndoStack.push`` then calls ``redo`` which skips that
first time.  Commands with a ``merge_key`` merge with the previous command of
the same key, so a mouse drag (placement, horizon, a spin box being scrolled)
is one undo step.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from PySide6.QtGui import QUndoCommand

from nodes.events import GraphEvent
from nodes.graph import Graph, Override

from .settings import logger

MERGE_ID = 0x4E43  # any constant: merging is decided by merge_key in mergeWith


class _Missing:
    """The sentinel of a ``ui`` key that was not there (it survives ``copy.deepcopy``,
    which the commands apply to old values)."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __repr__(self) -> str:
        return "<missing>"


_MISSING = _Missing()


class GraphCommand(QUndoCommand):
    """Base: ``_do`` applies the edit, ``_undo`` reverts it."""

    def __init__(self, graph: Graph, text: str) -> None:
        super().__init__(text)
        self.graph = graph
        self._skip_redo = False

    def apply(self) -> None:
        """Apply the edit now (raises the engine's error if it is refused)."""
        self._do()
        self._skip_redo = True

    def redo(self) -> None:
        if self._skip_redo:
            self._skip_redo = False
            return
        self._guard(self._do, "redo")

    def undo(self) -> None:
        self._guard(self._undo, "undo")

    def _guard(self, fn, what: str) -> None:
        # Inverse edits of a valid graph do not fail; if one does (a bug), it
        # must not escape into Qt's C++ caller.
        try:
            fn()
        except Exception:  # noqa: BLE001
            logger().exception("%s of '%s' failed", what, self.text())
            from .errors_ui import _hook
            import sys
            _hook(*sys.exc_info())

    def _do(self) -> None:
        raise NotImplementedError

    def _undo(self) -> None:
        raise NotImplementedError


def set_ui_value(graph: Graph, key: str, value: Any) -> None:
    """``graph.set_ui(key, value)``, or remove ``key`` when value is
    ``_MISSING`` (undo of the first write of a key must leave the ``ui``
    section as it was loaded, and the engine has no delete: the key is popped
    and the same ``ui_changed`` event emitted)."""
    if value is _MISSING:
        if key in graph.ui:
            graph.ui.pop(key)
            graph.events.emit(GraphEvent("ui_changed", None, {"key": key}))
    else:
        graph.set_ui(key, copy.deepcopy(value))


def camera_edit_values(graph: Graph, node_id: str, values: dict[str, Any]) -> dict[str, Any]:
    """The values an edit sets: an edit of an *auto* camera's FOV, height, pitch
    or roll also sets ``mode`` to ``manual`` (in the same command, so one undo
    brings auto back), and keeps the FOV, pitch and roll the auto camera last
    used (``nodes.library.camera_nodes.LAST_AUTO``) for the values not edited,
    so the camera does not jump to stale manual values."""
    node = graph.nodes.get(node_id)
    if node is None or node.type != "camera" or "mode" in values or node.params.get("mode") != "auto":
        return values
    from nodes.library.camera_nodes import LAST_AUTO, MANUAL_PARAMS
    if not any(name in MANUAL_PARAMS for name in values):
        return values
    out = {k: v for k, v in LAST_AUTO.get(node_id, {}).items() if k in MANUAL_PARAMS and k not in values}
    out.update(values)
    out["mode"] = "manual"
    return out


class SetParamsCommand(GraphCommand):
    """Set one or more parameters of one node."""

    def __init__(self, graph: Graph, node_id: str, values: dict[str, Any], text: str | None = None,
                 merge_key: Any = None) -> None:
        names = ", ".join(values)
        super().__init__(graph, text or f"Set {node_id}.{names}")
        self.node_id = node_id
        self.new = camera_edit_values(graph, node_id, dict(values))
        self.old: dict[str, Any] = {}
        #: auto-key: the keys an animated parameter had before this edit
        self.old_keys: dict[str, list] = {}
        #: the frame an animated parameter is keyed at (the current frame when first applied)
        self.frame = graph.frame
        self.merge_key = merge_key

    def _animated(self, name: str) -> bool:
        if name in self.old_keys:
            return True
        return self.frame is not None and bool(self.graph.animation.get(self.node_id, {}).get(name))

    def _do(self) -> None:
        node = self.graph.node(self.node_id)
        # check every value first, so a refused one changes nothing
        for name, value in self.new.items():
            param = node.schema.param(name)
            if param is None:
                self.graph.set_param(self.node_id, name, value)  # raises the engine's message
                continue
            param.coerce(value, f"node '{self.node_id}' parameter '{name}'")
        record = not self.old
        for name, value in self.new.items():
            if record:
                self.old[name] = copy.deepcopy(node.params.get(name))
            if self._animated(name):
                # auto-key (as Blender does): an animated parameter edited at a
                # frame gets (or replaces) its key there
                old_keys = self.graph.set_key(self.node_id, name, self.frame, value)
                self.old_keys.setdefault(name, old_keys)
            else:
                self.graph.set_param(self.node_id, name, value)

    def _undo(self) -> None:
        for name in reversed(list(self.old)):
            if name in self.old_keys:
                self.graph.set_keys(self.node_id, name, self.old_keys[name])
            else:
                self.graph.set_param(self.node_id, name, self.old[name])

    def id(self) -> int:  # noqa: A003 - Qt's name
        return MERGE_ID if self.merge_key is not None else -1

    def mergeWith(self, other: QUndoCommand) -> bool:  # noqa: N802 - Qt's name
        if not (isinstance(other, SetParamsCommand) and self.merge_key is not None
                and other.merge_key == self.merge_key and other.node_id == self.node_id):
            return False
        if other.frame != self.frame and (self.old_keys or other.old_keys):
            return False            # keys at two frames are two steps
        for name, old in other.old.items():
            self.old.setdefault(name, old)
        for name, keys in other.old_keys.items():
            self.old_keys.setdefault(name, keys)
        self.new.update(other.new)
        if all(self.graph.node(self.node_id).params.get(k) == v for k, v in self.old.items()) and all(
                self.graph.animation.get(self.node_id, {}).get(k, []) == v for k, v in self.old_keys.items()):
            self.setObsolete(True)
        return True


class SetOverrideCommand(GraphCommand):
    """Replace one output port by a file or constant (None clears it)."""

    def __init__(self, graph: Graph, node_id: str, port: str, override: Override | None) -> None:
        what = "Clear override" if override is None else f"Override ({override.kind})"
        super().__init__(graph, f"{what} {node_id}.{port}")
        self.node_id, self.port, self.override = node_id, port, override
        self.old: Override | None = None

    def _do(self) -> None:
        self.old = self.graph.set_override(self.node_id, self.port, copy.deepcopy(self.override))

    def _undo(self) -> None:
        self.graph.set_override(self.node_id, self.port, copy.deepcopy(self.old))


class SetBypassCommand(GraphCommand):
    """Bypass (or un-bypass) nodes."""

    def __init__(self, graph: Graph, values: dict[str, bool]) -> None:
        on = sum(values.values())
        super().__init__(graph, f"{'Bypass' if on else 'Enable'} {', '.join(values)}")
        self.values = dict(values)
        self.old: dict[str, bool] = {}

    def _do(self) -> None:
        for node_id in self.values:
            if self.values[node_id] and not self.graph.node(node_id).schema.bypass:
                self.graph.set_bypass(node_id, True)  # raises the engine's message
        self.old = {n: self.graph.set_bypass(n, v) for n, v in self.values.items()}

    def _undo(self) -> None:
        for n, v in self.old.items():
            self.graph.set_bypass(n, v)


class ConnectCommand(GraphCommand):
    """Link an output to an input (replacing the input's previous link)."""

    def __init__(self, graph: Graph, src: str, src_port: str, dst: str, dst_port: str,
                 text: str | None = None) -> None:
        super().__init__(graph, text or f"Connect {src}.{src_port} → {dst}.{dst_port}")
        self.link = (src, src_port, dst, dst_port)
        self.old: tuple[str, str] | None = None

    def _do(self) -> None:
        src, sport, dst, dport = self.link
        self.old = self.graph.links.get((dst, dport))
        self.graph.connect(src, sport, dst, dport)

    def _undo(self) -> None:
        _, _, dst, dport = self.link
        self.graph.disconnect(dst, dport)
        if self.old is not None:
            self.graph.connect(self.old[0], self.old[1], dst, dport)


class DisconnectCommand(GraphCommand):
    """Remove the links into the given inputs ``[(dst, dst_port), ...]``."""

    def __init__(self, graph: Graph, inputs: list[tuple[str, str]]) -> None:
        super().__init__(graph, "Disconnect " + ", ".join(f"{d}.{p}" for d, p in inputs))
        self.inputs = list(inputs)
        self.old: dict[tuple[str, str], tuple[str, str]] = {}

    def _do(self) -> None:
        self.old = {}
        for dst, dport in self.inputs:
            src = self.graph.disconnect(dst, dport)
            if src is not None:
                self.old[(dst, dport)] = src

    def _undo(self) -> None:
        for (dst, dport), (src, sport) in self.old.items():
            self.graph.connect(src, sport, dst, dport)


class SetUiCommand(GraphCommand):
    """Set one key of the graph's ``ui`` section (node positions, view state)."""

    def __init__(self, graph: Graph, key: str, value: Any, text: str, merge_key: Any = None) -> None:
        super().__init__(graph, text)
        self.key, self.value, self.merge_key = key, copy.deepcopy(value), merge_key
        self.old: Any = None
        self._recorded = False

    def _do(self) -> None:
        if not self._recorded:
            self.old = copy.deepcopy(self.graph.ui.get(self.key, _MISSING))
            self._recorded = True
        set_ui_value(self.graph, self.key, self.value)

    def _undo(self) -> None:
        set_ui_value(self.graph, self.key, self.old)

    def id(self) -> int:  # noqa: A003
        return MERGE_ID + 1 if self.merge_key is not None else -1

    def mergeWith(self, other: QUndoCommand) -> bool:  # noqa: N802
        if isinstance(other, SetUiCommand) and self.merge_key is not None and other.merge_key == self.merge_key \
                and other.key == self.key:
            self.value = other.value
            return True
        return False


# ----------------------------------------------------------------- nodes ----
@dataclass
class NodeSpec:
    """Everything needed to (re)create one node."""

    id: str
    type: str
    params: dict[str, Any]
    bypass: bool = False
    overrides: dict[str, Override] = field(default_factory=dict)
    #: keyframes, parameter -> [Key, ...] (``Graph.animation`` of the node)
    animation: dict[str, list] = field(default_factory=dict)


def _set_animation(graph: Graph, spec: NodeSpec) -> None:
    for name, keys in spec.animation.items():
        graph.set_keys(spec.id, name, list(keys))


def snapshot(graph: Graph, node_ids) -> tuple[list[NodeSpec], list[tuple[str, str, str, str]]]:
    """Specs of ``node_ids`` and every link touching them ``(src, sport, dst, dport)``."""
    ids = set(node_ids)
    specs = [NodeSpec(n, graph.nodes[n].type, copy.deepcopy(graph.nodes[n].params), graph.nodes[n].bypass,
                      copy.deepcopy(graph.nodes[n].overrides),
                      {p: list(k) for p, k in graph.animation.get(n, {}).items()}) for n in sorted(ids)]
    links = sorted((s, sp, d, dp) for (d, dp), (s, sp) in graph.links.items() if d in ids or s in ids)
    return specs, links


def _positions(graph: Graph) -> Any:
    return copy.deepcopy(graph.ui.get("positions", _MISSING))


class AddNodesCommand(GraphCommand):
    """Add nodes (with parameters, bypass and overrides), links and positions:
    adding from the menu, duplicating, and the inverse of removing."""

    def __init__(self, graph: Graph, specs: list[NodeSpec], links: list[tuple[str, str, str, str]] = (),
                 positions: dict[str, list[float]] | None = None, text: str | None = None) -> None:
        super().__init__(graph, text or "Add " + ", ".join(s.id for s in specs))
        self.specs, self.links, self.positions = list(specs), list(links), dict(positions or {})
        self.old_positions: Any = None
        self.replaced: dict[tuple[str, str], tuple[str, str]] = {}

    def _do(self) -> None:
        self.old_positions = _positions(self.graph)
        added: list[str] = []
        try:
            for s in self.specs:
                self.graph.add_node(s.type, s.id, s.params)
                added.append(s.id)
                if s.bypass:
                    self.graph.set_bypass(s.id, True)
                for port, ov in s.overrides.items():
                    self.graph.set_override(s.id, port, copy.deepcopy(ov))
                _set_animation(self.graph, s)
            self.replaced = {}
            for src, sport, dst, dport in self.links:
                if (dst, dport) in self.graph.links:
                    self.replaced[(dst, dport)] = self.graph.links[(dst, dport)]
                self.graph.connect(src, sport, dst, dport)
        except Exception:
            for node_id in reversed(added):  # leave the graph as it was
                self.graph.remove_node(node_id)
            for (dst, dport), (src, sport) in self.replaced.items():
                self.graph.connect(src, sport, dst, dport)
            raise
        if self.positions:
            pos = {} if self.old_positions is _MISSING else copy.deepcopy(self.old_positions)
            pos.update({k: list(v) for k, v in self.positions.items()})
            set_ui_value(self.graph, "positions", pos)

    def _undo(self) -> None:
        for s in reversed(self.specs):
            self.graph.remove_node(s.id)
        for (dst, dport), (src, sport) in self.replaced.items():
            self.graph.connect(src, sport, dst, dport)
        if self.positions:
            set_ui_value(self.graph, "positions", self.old_positions)


class RemoveNodesCommand(GraphCommand):
    """Remove nodes and their links; undo restores them exactly."""

    def __init__(self, graph: Graph, node_ids) -> None:
        ids = sorted(set(node_ids))
        super().__init__(graph, "Delete " + ", ".join(ids))
        self.ids = ids
        self.specs: list[NodeSpec] = []
        self.links: list[tuple[str, str, str, str]] = []
        self.old_positions: Any = None

    def _do(self) -> None:
        for n in self.ids:
            self.graph.node(n)  # raises for an unknown id before anything changes
        self.specs, self.links = snapshot(self.graph, self.ids)
        self.old_positions = _positions(self.graph)
        for n in self.ids:
            self.graph.remove_node(n)
        if self.old_positions is not _MISSING and any(n in self.old_positions for n in self.ids):
            set_ui_value(self.graph, "positions", {k: v for k, v in self.old_positions.items() if k not in self.ids})

    def _undo(self) -> None:
        for s in self.specs:
            self.graph.add_node(s.type, s.id, s.params)
            if s.bypass:
                self.graph.set_bypass(s.id, True)
            for port, ov in s.overrides.items():
                self.graph.set_override(s.id, port, copy.deepcopy(ov))
            _set_animation(self.graph, s)
        for src, sport, dst, dport in self.links:
            self.graph.connect(src, sport, dst, dport)
        set_ui_value(self.graph, "positions", self.old_positions)


def duplicate_specs(graph: Graph, node_ids, positions: dict[str, tuple[float, float]] | None = None,
                    offset=(40.0, 60.0)):
    """Specs, links and positions for copies of ``node_ids``: fresh ids,
    links among the copies kept, inputs from outside kept, outputs not.
    ``positions`` are where the originals are drawn (default: the graph's ``ui``)."""
    ids = sorted(set(node_ids))
    specs, links = snapshot(graph, ids)
    taken = set(graph.nodes)
    mapping: dict[str, str] = {}
    for s in specs:
        base = s.id.rstrip("0123456789").rstrip("_") or s.type
        k = 2
        while f"{base}_{k}" in taken:
            k += 1
        mapping[s.id] = f"{base}_{k}"
        taken.add(mapping[s.id])
    new_specs = [NodeSpec(mapping[s.id], s.type, s.params, s.bypass, s.overrides, s.animation) for s in specs]
    new_links = [(mapping.get(src, src), sport, mapping[dst], dport)
                 for src, sport, dst, dport in links if dst in mapping]
    if positions is None:
        positions = graph.ui.get("positions", {}) if isinstance(graph.ui.get("positions"), dict) else {}
    new_pos = {}
    for old, new in mapping.items():
        if old in positions:
            x, y = positions[old]
            new_pos[new] = [float(x) + offset[0], float(y) + offset[1]]
    return new_specs, new_links, new_pos, mapping
