"""The graph model: nodes, typed links, parameters, overrides and bypass.

Every edit goes through a method of :class:`Graph`, which checks it, applies
it and emits a :class:`~nodes.events.GraphEvent`.  The app's undo commands call
these methods; nothing here knows about Qt.
"""
from __future__ import annotations

import copy
import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any, Iterable

from .errors import GraphError
from .events import EventEmitter, GraphEvent
from .registry import canonical_type, get_schema
from .schema import NodeSchema
from .types import compatible

_ID_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass
class Override:
    """A replacement for one output port: a file (``path``) or a constant
    (``value``: a list of numbers, broadcast as a 1×1 layer or used as SH)."""

    kind: str                      # "file" or "constant"
    path: str | None = None
    value: list[float] | None = None

    def to_dict(self) -> dict:
        return {"kind": "file", "path": self.path} if self.kind == "file" else {"kind": "constant", "value": list(self.value)}


@dataclass
class Node:
    id: str
    type: str
    version: int
    params: dict[str, Any]
    bypass: bool = False
    overrides: dict[str, Override] = field(default_factory=dict)

    @property
    def schema(self) -> NodeSchema:
        return get_schema(self.type)


_IMMUTABLE = (str, int, float, bool, type(None))


def _plain_copy(value: Any) -> Any:
    """A deep copy of ``value``: dicts, lists and tuples rebuilt, scalars and strings shared,
    anything else (arrays, objects) through ``copy.deepcopy``."""
    if isinstance(value, _IMMUTABLE):
        return value
    if type(value) is dict:
        return {k: _plain_copy(v) for k, v in value.items()}
    if type(value) is list:
        return [_plain_copy(v) for v in value]
    if type(value) is tuple:
        return tuple(_plain_copy(v) for v in value)
    return copy.deepcopy(value)


class Graph:
    """A node graph.

    Links are stored by destination: ``links[(dst_id, dst_port)] = (src_id, src_port)``.
    ``base_dir`` is the folder relative paths are resolved against (the
    graph file's folder).  ``ui`` is free-form view state that batch replay ignores.
    """

    def __init__(self, base_dir: str | None = None) -> None:
        self.nodes: dict[str, Node] = {}
        self.links: dict[tuple[str, str], tuple[str, str]] = {}
        self.ui: dict[str, Any] = {}
        #: keyframed parameters, node id -> parameter -> keys (nodes/animation.py)
        self.animation: dict[str, dict[str, list]] = {}
        #: the current frame (None: none set); see :func:`go_to_frame`
        self.frame: float | None = None
        self.base_dir = base_dir
        self.events = EventEmitter()

    # ----- queries -------------------------------------------------------------
    def node(self, node_id: str) -> Node:
        try:
            return self.nodes[node_id]
        except KeyError:
            raise GraphError(f"no node with id '{node_id}' (nodes: {', '.join(sorted(self.nodes)) or 'none'})",
                             field=f"nodes.{node_id}") from None

    def inputs_of(self, node_id: str) -> dict[str, tuple[str, str]]:
        """``{input port: (src_id, src_port)}`` of one node."""
        return {port: src for (dst, port), src in self.links.items() if dst == node_id}

    def upstream(self, node_id: str) -> set[str]:
        """Every node that ``node_id`` depends on (not itself)."""
        seen: set[str] = set()
        stack = [node_id]
        while stack:
            for src, _ in self.inputs_of(stack.pop()).values():
                if src not in seen:
                    seen.add(src)
                    stack.append(src)
        return seen

    def downstream(self, node_id: str) -> set[str]:
        """Every node that depends on ``node_id`` (not itself)."""
        seen: set[str] = set()
        stack = [node_id]
        while stack:
            cur = stack.pop()
            for (dst, _), (src, _) in self.links.items():
                if src == cur and dst not in seen:
                    seen.add(dst)
                    stack.append(dst)
        return seen

    def topological_order(self, targets: Iterable[str] | None = None) -> list[str]:
        """Nodes in dependency order (sources first); only those needed by
        ``targets`` when given.  Ties are broken by id, so the order is stable."""
        wanted = set(self.nodes) if targets is None else set().union(*({t} | self.upstream(t) for t in targets))
        order: list[str] = []
        done: set[str] = set()

        def visit(n: str) -> None:
            if n in done:
                return
            done.add(n)
            for port in sorted(self.inputs_of(n)):
                visit(self.links[(n, port)][0])
            order.append(n)

        for n in sorted(wanted):
            visit(n)
        return order

    def output_nodes(self) -> list[str]:
        """Ids of the sink nodes (save, export, viewer), sorted."""
        return sorted(i for i, n in self.nodes.items() if n.schema.output_node)

    # ----- edits ---------------------------------------------------------------
    def new_id(self, type_id: str) -> str:
        """A fresh stable id ``<type>``, ``<type>_2``, ..."""
        base = canonical_type(type_id)
        if base not in self.nodes:
            return base
        k = 2
        while f"{base}_{k}" in self.nodes:
            k += 1
        return f"{base}_{k}"

    def add_node(self, type_id: str, node_id: str | None = None, params: dict[str, Any] | None = None) -> Node:
        """Add a node of ``type_id`` with default parameters updated by ``params``."""
        schema = get_schema(type_id)
        node_id = node_id or self.new_id(schema.type_id)
        if not _ID_RE.match(node_id):
            raise GraphError(f"node id {node_id!r} is not valid (letters, digits, _ and -, not starting with a digit)")
        if node_id in self.nodes:
            raise GraphError(f"a node with id '{node_id}' already exists", field=f"nodes.{node_id}")
        values = schema.default_params()
        for name, value in (params or {}).items():
            values[name] = self._coerce_param(schema, node_id, name, value)
        node = Node(node_id, schema.type_id, schema.version, values)
        self.nodes[node_id] = node
        self.events.emit(GraphEvent("node_added", node_id, {"type": schema.type_id}))
        return node

    def remove_node(self, node_id: str) -> None:
        """Remove a node and every link to or from it."""
        self.node(node_id)
        for key, src in list(self.links.items()):
            if key[0] == node_id or src[0] == node_id:
                self.disconnect(*key)
        del self.nodes[node_id]
        self.animation.pop(node_id, None)
        self.events.emit(GraphEvent("node_removed", node_id))

    def check_link(self, src_id: str, src_port: str, dst_id: str, dst_port: str) -> str | None:
        """Why the link would be refused, or None when it may be made."""
        if src_id not in self.nodes:
            return f"no node '{src_id}'"
        if dst_id not in self.nodes:
            return f"no node '{dst_id}'"
        out = self.nodes[src_id].schema.output(src_port)
        inp = self.nodes[dst_id].schema.input(dst_port)
        if out is None:
            return f"node '{src_id}' has no output '{src_port}'"
        if inp is None:
            return f"node '{dst_id}' has no input '{dst_port}'"
        if not compatible(out.type, inp.type):
            return (f"type mismatch: '{src_id}.{src_port}' gives {out.type.value}, "
                    f"'{dst_id}.{dst_port}' takes {inp.type.value}")
        if src_id == dst_id or dst_id in self.upstream(src_id):
            return f"linking '{src_id}' to '{dst_id}' would make a cycle"
        return None

    def connect(self, src_id: str, src_port: str, dst_id: str, dst_port: str) -> None:
        """Link an output to an input (replacing the input's previous link).

        Raises GraphError when the ports do not exist, the types do not match
        or the link would make a cycle.
        """
        why = self.check_link(src_id, src_port, dst_id, dst_port)
        if why:
            raise GraphError(f"cannot link {src_id}.{src_port} → {dst_id}.{dst_port}: {why}",
                             field=f"nodes.{dst_id}.inputs.{dst_port}")
        if (dst_id, dst_port) in self.links:
            self.disconnect(dst_id, dst_port)
        self.links[(dst_id, dst_port)] = (src_id, src_port)
        self.events.emit(GraphEvent("link_added", dst_id, {"port": dst_port, "source": [src_id, src_port]}))

    def disconnect(self, dst_id: str, dst_port: str) -> tuple[str, str] | None:
        """Remove the link into ``dst_id.dst_port``; returns the old source."""
        src = self.links.pop((dst_id, dst_port), None)
        if src is not None:
            self.events.emit(GraphEvent("link_removed", dst_id, {"port": dst_port, "source": list(src)}))
        return src

    def set_param(self, node_id: str, name: str, value: Any) -> Any:
        """Set one parameter (checked against its schema); returns the old value."""
        node = self.node(node_id)
        value = self._coerce_param(node.schema, node_id, name, value)
        old = node.params.get(name)
        node.params[name] = value
        self.events.emit(GraphEvent("param_changed", node_id, {"param": name, "value": value, "old": old}))
        return old

    def set_override(self, node_id: str, port: str, override: Override | None) -> Override | None:
        """Replace output ``port`` by a file or constant (None clears it)."""
        node = self.node(node_id)
        if node.schema.output(port) is None:
            raise GraphError(f"node '{node_id}' has no output '{port}' to override", field=f"nodes.{node_id}.overrides.{port}")
        if override is not None:
            _check_override(override, f"node '{node_id}' override of '{port}'", field=f"nodes.{node_id}.overrides.{port}")
        old = node.overrides.pop(port, None)
        if override is not None:
            node.overrides[port] = override
        self.events.emit(GraphEvent("override_changed", node_id, {"port": port}))
        return old

    def set_bypass(self, node_id: str, bypass: bool) -> bool:
        """Bypass a node (its schema says which input passes to which output)."""
        node = self.node(node_id)
        if bypass and not node.schema.bypass:
            raise GraphError(f"node '{node_id}' ({node.type}) cannot be bypassed", field=f"nodes.{node_id}.bypass")
        old = node.bypass
        node.bypass = bool(bypass)
        self.events.emit(GraphEvent("bypass_changed", node_id, {"bypass": node.bypass}))
        return old

    # ----- keyframes (nodes/keyframes.py) ----------------------------------------
    def keys(self, node_id: str, name: str) -> list:
        """The keys of ``node_id.name`` sorted by frame (a new list; empty: not animated)."""
        self.node(node_id)
        return list(self.animation.get(node_id, {}).get(name, []))

    def set_keys(self, node_id: str, name: str, keys) -> list:
        """Replace every key of one parameter (empty: not animated); returns the old keys.
        Checked first (:func:`nodes.keyframes.set_keys`); emits ``keys_changed``."""
        from .keyframes import set_keys
        return set_keys(self, node_id, name, keys)

    def set_key(self, node_id: str, name: str, frame: float, value: Any, interp: str | None = None) -> list:
        """Add or replace the key of ``node_id.name`` at ``frame`` (``value`` in the
        parameter's unit; ``interp`` None keeps the replaced key's, else ``smooth``);
        returns the old keys."""
        old = self.keys(node_id, name)
        at = next((k for k in old if k.frame == frame), None)
        from .animation import Key
        key = Key(frame, value, interp or (at.interp if at is not None else "smooth"))
        self.set_keys(node_id, name, [k for k in old if k.frame != frame] + [key])
        return old

    def remove_key(self, node_id: str, name: str, frame: float) -> list:
        """Remove the key of ``node_id.name`` at ``frame``; returns the old keys.

        Raises
        ------
        GraphError
            The parameter has no key at ``frame`` (naming node, parameter and frame).
        """
        from .keyframes import animatable
        animatable(self, node_id, name)
        old = self.keys(node_id, name)
        if not any(k.frame == frame for k in old):
            raise GraphError(f"node '{node_id}' parameter '{name}' has no key at frame {frame!r:.20}",
                             field=f"animation.{node_id}.{name}")
        self.set_keys(node_id, name, [k for k in old if k.frame != frame])
        return old

    def go_to_frame(self, frame: float) -> dict:
        """Make ``frame`` current: every animated parameter set to its value there
        (:func:`nodes.keyframes.go_to_frame`); returns what was set."""
        from .keyframes import go_to_frame
        return go_to_frame(self, frame)

    def set_ui(self, key: str, value: Any) -> None:
        self.ui[key] = value
        self.events.emit(GraphEvent("ui_changed", None, {"key": key}))

    def copy(self) -> "Graph":
        """A deep copy without listeners (the app makes one for every frame of a drag: plain
        containers and scalars are copied directly, in a fifth of ``copy.deepcopy``'s time)."""
        g = Graph(self.base_dir)
        g.nodes = {k: dataclasses.replace(n, params=_plain_copy(n.params), overrides={
                       port: dataclasses.replace(ov, value=_plain_copy(ov.value)) for port, ov in n.overrides.items()})
                   for k, n in self.nodes.items()}
        g.links = dict(self.links)
        g.ui = _plain_copy(self.ui)
        g.animation = _plain_copy(self.animation)
        g.frame = self.frame
        return g

    @staticmethod
    def _coerce_param(schema: NodeSchema, node_id: str, name: str, value: Any) -> Any:
        param = schema.param(name)
        if param is None:
            known = ", ".join(p.name for p in schema.params) or "none"
            raise GraphError(f"node '{node_id}' ({schema.type_id}) has no parameter '{name}' (parameters: {known})",
                             field=f"nodes.{node_id}.params.{name}")
        try:
            return param.coerce(value, f"node '{node_id}' parameter '{name}'")
        except GraphError as exc:
            raise GraphError(str(exc), field=f"nodes.{node_id}.params.{name}") from None


#: the most numbers a constant override holds (27: RGB SH lighting) and the
#: longest path a file override names.
MAX_CONSTANT_LENGTH = 27
MAX_OVERRIDE_PATH = 4096


def _check_override(ov: Override, where: str, field: str | None = None) -> None:
    """Refuse an override that no port could use: a file override without a
    usable path, a constant that is not 1 to 27 finite numbers, an unknown kind.

    Parameters
    ----------
    ov : Override
        The override.
    where : str
        What it is, for the message.
    field : str, optional
        The dotted field the error names (``nodes.blend.overrides.composite``).

    Raises
    ------
    GraphError
    """
    from .schema import _short, finite_number
    if ov.kind == "file":
        if not isinstance(ov.path, str) or not ov.path:
            raise GraphError(f"{where}: a file override needs a path", field=field)
        if len(ov.path) > MAX_OVERRIDE_PATH or "\x00" in ov.path:
            raise GraphError(f"{where}: the path is not usable ({len(ov.path)} characters"
                             f"{', with a NUL character' if chr(0) in ov.path else ''})", field=field)
    elif ov.kind == "constant":
        if not isinstance(ov.value, (list, tuple)) or not ov.value:
            raise GraphError(f"{where}: a constant override needs a list of numbers, got {_short(ov.value)}",
                             field=field)
        if len(ov.value) > MAX_CONSTANT_LENGTH:
            raise GraphError(f"{where}: a constant override holds at most {MAX_CONSTANT_LENGTH} numbers, "
                             f"got {len(ov.value)}", field=field)
        try:
            ov.value = [finite_number(v, f"{where}, number {k}") for k, v in enumerate(ov.value)]
        except GraphError as exc:
            raise GraphError(str(exc), field=field) from None
    else:
        raise GraphError(f"{where}: override kind must be 'file' or 'constant', got {_short(ov.kind)}", field=field)
