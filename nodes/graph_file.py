"""Graph files (SPEC section 4): versioned JSON, loaded whole or refused.

```
{"schema": 1, "app_version": "...",
 "nodes": {id: {"type": ..., "version": ..., "params": {...},
                "inputs": {port: [src_id, src_port]},
                "bypass": false, "overrides": {port: {"kind": "file", "path": ...}}}},
 "ui": {...}}
```

Older schema versions are migrated step by step (:data:`SCHEMA_MIGRATIONS`);
an older node version is migrated by its type's ``migrate`` hook; anything
newer than this build is refused with a message naming the file and field.
"""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any, Callable

from renderer.atomic import atomic_write_text
from renderer.errors import NeucompError
from renderer.user_files import read_user_bytes

from .errors import GraphError, GraphFileError
from .graph import Graph, Override
from .registry import get_schema
from .schema import _short

SCHEMA_VERSION = 1
APP_VERSION = "0.1.0"

#: the largest graph file that is read (bytes); the bundled ones are a few kB.
MAX_GRAPH_BYTES = 16 * 1024 * 1024
#: the deepest nesting of JSON arrays and objects a graph may have (the
#: bundled graphs reach 5); checked before the parser can recurse.
MAX_GRAPH_DEPTH = 64
#: the longest node id.
MAX_ID_LENGTH = 200
#: node positions in ``ui.positions`` lie within this of the origin.
MAX_POSITION = 1e9

_STRING_RE = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"')
_NOT_BRACKET_RE = re.compile(r"[^\[\]{}]+")


def json_depth(text: str) -> int:
    """The deepest nesting of arrays and objects in JSON ``text``, without parsing it.

    Brackets inside strings do not count; malformed text gives some number
    (the parser then refuses it anyway).

    Parameters
    ----------
    text : str
        JSON text, of any size (linear time, no recursion).

    Returns
    -------
    int
        0 for a bare value, 1 for ``[1, 2]``, 2 for ``{"a": [1]}`` ….
    """
    brackets = _NOT_BRACKET_RE.sub("", _STRING_RE.sub('""', text))
    depth = deepest = 0
    for ch in brackets:
        if ch in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
        else:
            depth -= 1
    return deepest


def _migrate_schema_0(data: dict) -> dict:
    """Schema 0 (pre-release) kept links in a top-level list
    ``[[src, src_port, dst, dst_port], ...]`` and had no per-node versions."""
    data = dict(data)
    nodes = {k: dict(v) if isinstance(v, dict) else v for k, v in data["nodes"].items()}
    links = data.pop("links", [])
    if not isinstance(links, list):
        raise GraphError("'links' must be a list in a schema 0 graph", field="links")
    for k, link in enumerate(links):
        if not (isinstance(link, list) and len(link) == 4 and all(isinstance(x, str) for x in link)):
            raise GraphError("each link must be [src, src_port, dst, dst_port]", field=f"links[{k}]")
        src, sport, dst, dport = link
        if dst not in nodes or not isinstance(nodes[dst], dict):
            raise GraphError(f"link into unknown node {_short(dst)}", field=f"links[{k}]")
        inputs = nodes[dst].setdefault("inputs", {})
        if not isinstance(inputs, dict):
            raise GraphError("'inputs' must be an object of port → [node, port]", field=f"nodes.{dst}.inputs")
        nodes[dst]["inputs"] = inputs = dict(inputs)
        inputs[dport] = [src, sport]
    for node in nodes.values():
        if isinstance(node, dict):
            node.setdefault("version", 1)
    data["nodes"] = nodes
    data["schema"] = 1
    return data


#: ``SCHEMA_MIGRATIONS[n]`` turns a schema-n document into schema n+1.
SCHEMA_MIGRATIONS: dict[int, Callable[[dict], dict]] = {0: _migrate_schema_0}


def graph_to_dict(graph: Graph) -> dict[str, Any]:
    """The JSON document of a graph (current schema)."""
    nodes: dict[str, Any] = {}
    for node_id in sorted(graph.nodes):
        node = graph.nodes[node_id]
        entry: dict[str, Any] = {
            "type": node.type, "version": node.version, "params": dict(node.params),
            "inputs": {port: list(src) for port, src in sorted(graph.inputs_of(node_id).items())},
        }
        if node.bypass:
            entry["bypass"] = True
        if node.overrides:
            entry["overrides"] = {p: ov.to_dict() for p, ov in sorted(node.overrides.items())}
        nodes[node_id] = entry
    doc = {"schema": SCHEMA_VERSION, "app_version": APP_VERSION, "nodes": nodes, "ui": graph.ui}
    if getattr(graph, "animation", None):
        from .animation import animation_to_dict
        doc["animation"] = animation_to_dict(graph.animation)
    return doc


def graph_from_dict(data: Any, *, base_dir: str | None = None) -> Graph:
    """Build a graph from a JSON document, migrating older versions.

    Raises
    ------
    GraphError
        With ``field`` set to the dotted path of the first problem.
    """
    if not isinstance(data, dict):
        raise GraphError("the file is not a graph (expected a JSON object)")
    if "nodes" not in data or "schema" not in data:
        raise GraphError("the file is not a graph (no 'schema' and 'nodes')")
    if not isinstance(data["nodes"], dict):      # in every schema version
        raise GraphError("'nodes' must be an object of id → node", field="nodes")
    schema = data["schema"]
    if isinstance(schema, bool) or not isinstance(schema, int):
        raise GraphError(f"'schema' must be an integer, got {_short(schema)}", field="schema")
    if schema > SCHEMA_VERSION:
        raise GraphError(f"schema version {_short(schema)} is newer than this Neucomp understands ({SCHEMA_VERSION}); "
                         "update Neucomp", field="schema")
    if schema < 0:
        raise GraphError(f"unknown schema version {_short(schema)}", field="schema")
    while schema < SCHEMA_VERSION:
        data = SCHEMA_MIGRATIONS[schema](data)
        schema = data["schema"]
    nodes = data["nodes"]
    ui = check_ui(data.get("ui", {}))

    graph = Graph(base_dir)
    pending_links: list[tuple[str, str, str, str]] = []
    for node_id, entry in nodes.items():
        if not isinstance(node_id, str):
            raise GraphError(f"node ids must be strings, got {_short(node_id)}", field="nodes")
        if len(node_id) > MAX_ID_LENGTH:
            raise GraphError(f"a node id is {len(node_id)} characters long (at most {MAX_ID_LENGTH})",
                             field=f"nodes.{node_id[:40]}…")
        where = f"nodes.{node_id}"
        if not isinstance(entry, dict):
            raise GraphError("a node must be an object", field=where)
        type_id = entry.get("type")
        if not isinstance(type_id, str):
            raise GraphError(f"missing or non-string 'type' ({_short(type_id)})", field=f"{where}.type")
        try:
            node_schema = get_schema(type_id)
        except GraphError as exc:
            raise GraphError(str(exc), field=f"{where}.type") from None
        version = entry.get("version", node_schema.version)
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise GraphError(f"'version' must be a positive integer, got {_short(version)}", field=f"{where}.version")
        params = entry.get("params", {})
        if not isinstance(params, dict):
            raise GraphError("'params' must be an object", field=f"{where}.params")
        _check_names(params, f"{where}.params", "parameter name")
        if version > node_schema.version:
            raise GraphError(f"node '{node_id}' is {type_id} version {_short(version)}, newer than this Neucomp's "
                             f"version {node_schema.version}", field=f"{where}.version")
        if version < node_schema.version:
            if node_schema.migrate is None:
                raise GraphError(f"node '{node_id}' is {type_id} version {version} and there is no migration "
                                 f"to version {node_schema.version}", field=f"{where}.version")
            params = node_schema.migrate(version, dict(params))
        graph.add_node(node_schema.type_id, node_id, params)
        bypass = entry.get("bypass", False)
        if not isinstance(bypass, bool):
            raise GraphError("'bypass' must be true or false", field=f"{where}.bypass")
        if bypass:
            graph.set_bypass(node_id, True)
        overrides = entry.get("overrides", {})
        if not isinstance(overrides, dict):
            raise GraphError("'overrides' must be an object", field=f"{where}.overrides")
        _check_names(overrides, f"{where}.overrides", "port name")
        for port, ov in overrides.items():
            if not isinstance(ov, dict):
                raise GraphError("an override must be an object", field=f"{where}.overrides.{port}")
            graph.set_override(node_id, port, Override(kind=ov.get("kind"), path=ov.get("path"), value=ov.get("value")))
        # set_override names the field of every problem it finds
        inputs = entry.get("inputs", {})
        if not isinstance(inputs, dict):
            raise GraphError("'inputs' must be an object of port → [node, port]", field=f"{where}.inputs")
        _check_names(inputs, f"{where}.inputs", "port name")
        for port, src in inputs.items():
            if not (isinstance(src, list) and len(src) == 2 and all(isinstance(s, str) for s in src)):
                raise GraphError(f"a link must be [source node id, source port], got {_short(src)}",
                                 field=f"{where}.inputs.{port}")
            if any(len(s) > MAX_ID_LENGTH for s in src):
                raise GraphError(f"a link names a node or port of more than {MAX_ID_LENGTH} characters",
                                 field=f"{where}.inputs.{port}")
            pending_links.append((src[0], src[1], node_id, port))
    for src, sport, dst, dport in pending_links:
        graph.connect(src, sport, dst, dport)
    if "animation" in data:
        from .animation import parse_animation
        graph.animation = parse_animation(data["animation"], graph)
    graph.ui = ui
    return graph


def _check_names(mapping: dict, where: str, what: str) -> None:
    """Refuse keys of ``mapping`` longer than :data:`MAX_ID_LENGTH` (they would make messages unreadable)."""
    for key in mapping:
        if len(key) > MAX_ID_LENGTH:
            raise GraphError(f"a {what} is {len(key)} characters long (at most {MAX_ID_LENGTH})",
                             field=f"{where}.{key[:40]}…")


def check_ui(ui: Any) -> dict:
    """Check a graph's ``ui`` block: an object whose ``positions`` (when
    present) maps node ids to finite ``[x, y]`` pairs.

    Parameters
    ----------
    ui : Any
        The ``ui`` value of a graph document.

    Returns
    -------
    dict
        ``ui`` itself (positions as lists of two floats).

    Raises
    ------
    GraphError
        Naming the field (``ui.positions.photo``) of the first problem.
    """
    if not isinstance(ui, dict):
        raise GraphError(f"'ui' must be an object, got {_short(ui)}", field="ui")
    if "positions" not in ui:
        return ui
    positions = ui["positions"]
    if not isinstance(positions, dict):
        raise GraphError(f"'ui.positions' must be an object of node id → [x, y], got {_short(positions)}",
                         field="ui.positions")
    checked = {}
    for node_id, pos in positions.items():
        where = f"ui.positions.{node_id[:MAX_ID_LENGTH]}"
        if not (isinstance(pos, (list, tuple)) and len(pos) == 2):
            raise GraphError(f"a position must be [x, y], got {_short(pos)}", field=where)
        xy = []
        for v in pos:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, int) and v.bit_length() > 64) \
                    or not math.isfinite(v) or abs(v) > MAX_POSITION:
                raise GraphError(f"a position must be two finite numbers of at most {MAX_POSITION:g} in size, "
                                 f"got {_short(pos)}", field=where)
            xy.append(v)
        checked[node_id] = xy
    return {**ui, "positions": checked}


def loads_graph(text: str, *, source: str = "<string>", base_dir: str | None = None) -> Graph:
    """Parse a graph from JSON text; errors name ``source`` and the field.

    Parameters
    ----------
    text : str
        The JSON document (at most :data:`MAX_GRAPH_BYTES` characters, nested
        at most :data:`MAX_GRAPH_DEPTH` deep).
    source : str
        The file name (or what the text is) for messages.
    base_dir : str, optional
        The folder relative paths in the graph resolve against.

    Returns
    -------
    Graph

    Raises
    ------
    GraphFileError
        For every problem, naming ``source`` and (when known) the field.
    """
    if len(text) > MAX_GRAPH_BYTES:
        raise GraphFileError(f"{source}: the graph is {len(text) / 2**20:.1f} MB long, more than the "
                             f"{MAX_GRAPH_BYTES // 2**20} MB a graph may be")
    depth = json_depth(text)
    if depth > MAX_GRAPH_DEPTH:
        raise GraphFileError(f"{source}: the document is nested {depth} deep, more than the {MAX_GRAPH_DEPTH} "
                             "a graph may be")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GraphFileError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    except ValueError as exc:        # an integer of more than 4,300 digits
        raise GraphFileError(f"{source}: not a usable JSON document ({str(exc).split(':')[0]})") from None
    except RecursionError:
        raise GraphFileError(f"{source}: the document is nested too deeply") from None
    try:
        return graph_from_dict(data, base_dir=base_dir)
    except GraphError as exc:
        where = f" (at {exc.field})" if exc.field else ""
        raise GraphFileError(f"{source}{where}: {exc}", field=exc.field) from None
    except RecursionError:
        raise GraphFileError(f"{source}: the document is nested too deeply") from None


def load_graph(path: str | os.PathLike) -> Graph:
    """Load a graph file; relative paths inside it resolve against its folder.

    Parameters
    ----------
    path : str or PathLike
        The graph file (at most :data:`MAX_GRAPH_BYTES`, UTF-8 JSON).

    Returns
    -------
    Graph

    Raises
    ------
    GraphFileError
        Naming the file (and field) for every problem: missing, a folder,
        unreadable, too large, not UTF-8, nested too deeply, not valid JSON,
        or a graph the engine refuses.
    """
    p = Path(path)
    try:
        size = p.stat().st_size if p.is_file() else 0
    except (OSError, ValueError):
        size = 0                         # read_user_bytes names the problem
    if size > MAX_GRAPH_BYTES:
        raise GraphFileError(f"{p}: the file is {size / 2**20:.1f} MB, more than the {MAX_GRAPH_BYTES // 2**20} MB "
                             "a graph may be")
    try:
        raw = read_user_bytes(p, "a graph file")
    except NeucompError as exc:
        raise GraphFileError(str(exc)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise GraphFileError(f"{p}: not a graph file (not UTF-8 text)") from None
    if not text.strip():
        raise GraphFileError(f"{p}: the file holds only white space")
    return loads_graph(text, source=str(p), base_dir=str(p.resolve().parent))


def dumps_graph(graph: Graph) -> str:
    """JSON text of a graph, stable (sorted ids, two-space indent)."""
    return json.dumps(graph_to_dict(graph), indent=2, sort_keys=False) + "\n"


def save_graph(graph: Graph, path: str | os.PathLike) -> None:
    """Save atomically: temporary file, fsync, rename; a failed save never
    damages the previous file."""
    p = Path(path)
    if not p.parent.is_dir():
        raise GraphFileError(f"{p}: the folder {p.parent} does not exist")
    try:
        atomic_write_text(p, dumps_graph(graph))
    except OSError as exc:
        raise GraphFileError(f"{p}: cannot be written ({exc.strerror or exc})") from None
    graph.base_dir = str(p.resolve().parent)


__all__ = ["SCHEMA_VERSION", "MAX_GRAPH_BYTES", "MAX_GRAPH_DEPTH", "json_depth", "check_ui", "graph_to_dict", "graph_from_dict", "loads_graph", "load_graph",
           "dumps_graph", "save_graph", "NeucompError"]
