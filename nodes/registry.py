"""The registry of node types.  Node modules call :func:`register` (or decorate
their ``execute`` with :func:`node`) at import; the registry imports the
built-in modules, then the user's node modules, on first use.

User node types (plugins) come from two places, loaded in this order:

1. the Python entry point group ``neucomp.nodes``: each entry point names a
   module (imported; it registers its types) or a function (called with no
   arguments; it registers its types or returns them), e.g. in a plugin's
   ``pyproject.toml``::

       [project.entry-points."neucomp.nodes"]
       example = "neucomp_example_nodes"

2. the ``*.py`` files of the user node folders: ``$NEUCOMP_NODE_PATH`` (folders
   separated by ``os.pathsep``) when it is set, else
   ``$XDG_CONFIG_HOME/neucomp/nodes`` (``~/.config/neucomp/nodes``).  Files
   whose name starts with ``_`` are skipped.

A plugin that fails to import, raises, registers a bad schema or reuses a
built-in type id is skipped whole (any type it had registered is removed):
a warning is logged on the ``neucomp.nodes`` logger and
:func:`plugin_failures` lists it with a one-line reason (``neucomp nodes``
shows them).  ``NEUCOMP_NO_PLUGINS=1`` loads no plugins at all.
"""
from __future__ import annotations

import logging
import os
import re
import threading
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from .errors import GraphError
from .schema import NodeSchema, Param, Port
from .types import PortType

log = logging.getLogger("neucomp.nodes")

#: the entry point group of user node types.
ENTRY_POINT_GROUP = "neucomp.nodes"
#: a type id: letters, digits, ``_``, ``.`` and ``-``, starting with a letter or ``_``.
TYPE_ID = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]{0,63}")

_SCHEMAS: dict[str, NodeSchema] = {}
_ALIASES: dict[str, str] = {}
#: type id → where it came from: ``builtin``, ``entry point NAME (VALUE)``,
#: ``file PATH``, or ``""`` for a type registered directly by code.
_ORIGINS: dict[str, str] = {}
_BUILTIN: set[str] = set()
#: the source being loaded (builtin or a plugin), None outside loading
_source: str | None = None
_lock = threading.RLock()


@dataclass(frozen=True)
class PluginFailure:
    """A plugin that was skipped: where it came from and why (one line)."""

    source: str
    reason: str

    def to_dict(self) -> dict:
        return {"source": self.source, "reason": self.reason}


_FAILURES: list[PluginFailure] = []


def _check_schema(schema: NodeSchema) -> None:
    """Raise ValueError when ``schema`` is not a well-formed node type."""
    if not isinstance(schema, NodeSchema):
        raise ValueError(f"expected a NodeSchema, got {type(schema).__name__}")
    tid = schema.type_id
    if not isinstance(tid, str) or not TYPE_ID.fullmatch(tid):
        raise ValueError(f"node type id {tid!r}: use letters, digits, '_', '.' or '-' (at most 64)")
    if not callable(schema.execute):
        raise ValueError(f"node type {tid!r}: execute is not callable")
    for what in ("title", "category", "description"):
        if not isinstance(getattr(schema, what), str):
            raise ValueError(f"node type {tid!r}: {what} must be a string")
    if not isinstance(schema.version, int) or isinstance(schema.version, bool) or schema.version < 1:
        raise ValueError(f"node type {tid!r}: version must be an integer >= 1")
    for group in ("inputs", "outputs"):
        ports = getattr(schema, group)
        names = [p.name for p in ports]
        if len(set(names)) != len(names):
            raise ValueError(f"node type {tid!r}: two {group} share a name")
        for port in ports:
            if not isinstance(port, Port) or not isinstance(port.type, PortType):
                raise ValueError(f"node type {tid!r}: {group} must be Ports with a PortType")
    names = [p.name for p in schema.params]
    if len(set(names)) != len(names):
        raise ValueError(f"node type {tid!r}: two parameters share a name")
    for param in schema.params:
        if not isinstance(param, Param):
            raise ValueError(f"node type {tid!r}: params must be Params, got {type(param).__name__}")
        try:
            param.check_default()
        except ValueError as exc:
            raise ValueError(f"node type {tid!r}: {exc}") from None
    for out, inp in dict(schema.bypass).items():
        if schema.output(out) is None or schema.input(inp) is None:
            raise ValueError(f"node type {tid!r}: bypass {out!r} → {inp!r} names a port it does not have")
    for port in schema.inputs:
        if port.bypass_only and not (port.optional and port.name in schema.bypass.values()):
            raise ValueError(f"node type {tid!r}: input {port.name!r} is bypass_only, so it must be "
                             f"optional and passed by the bypass")


def register(schema: NodeSchema) -> NodeSchema:
    """Add a node type; its ``legacy_ids`` become aliases.  Returns the schema.

    Raises
    ------
    ValueError
        For a malformed schema, a type id registered twice, or a plugin's
        type that would replace a built-in one.
    """
    with _lock:
        _check_schema(schema)
        tid = schema.type_id
        plugin = _source not in (None, "builtin")
        if plugin and (tid in _BUILTIN or _ALIASES.get(tid) in _BUILTIN
                       or any(_ALIASES.get(old) in _BUILTIN or old in _BUILTIN for old in schema.legacy_ids)):
            raise ValueError(f"node type {tid!r} is built in: a plugin may not replace it")
        if tid in _SCHEMAS and _SCHEMAS[tid] is not schema:
            where = _ORIGINS.get(tid) or "code"
            raise ValueError(f"node type {tid!r} is registered twice (first by {where})")
        _SCHEMAS[tid] = schema
        _ORIGINS[tid] = _source or ""
        if _source == "builtin":
            _BUILTIN.add(tid)
        for old in schema.legacy_ids:
            _ALIASES[old] = tid
    return schema


def node(type_id: str, *, title: str, category: str, description: str | None = None,
         **schema: Any) -> Callable[[Callable], Callable]:
    """Declare a node type beside its ``execute`` (the house style)::

        @node("gain", title="Gain", category="Compositing",
              inputs=(Port("image", PortType.IMAGE, "the picture"),),
              outputs=(Port("image", PortType.IMAGE, "the picture times gain"),),
              params=(Param("gain", float, default=1.0, min=0.0, max=4.0, unit="×",
                            description="the factor"),))
        def gain(ctx, inputs, params):
            "Multiplies an image by a factor."
            return {"image": inputs["image"] * params["gain"]}

    ``description`` defaults to the first paragraph of the function's
    docstring; every other keyword is a :class:`~nodes.schema.NodeSchema`
    field.  The function is registered and returned unchanged; its schema is
    its ``schema`` attribute.
    """
    def declare(execute: Callable) -> Callable:
        text = description
        if text is None:
            doc = (execute.__doc__ or "").strip()
            text = " ".join(doc.split("\n\n")[0].split())
        s = register(NodeSchema(type_id=type_id, title=title, category=category, description=text,
                                execute=execute, **schema))
        execute.schema = s
        return execute
    return declare


def get_schema(type_id: str) -> NodeSchema:
    """The schema of ``type_id`` (or of the type it was renamed to).

    Raises GraphError for an unknown type, listing the known ones.
    """
    load_builtin_nodes()
    type_id = _ALIASES.get(type_id, type_id)
    try:
        return _SCHEMAS[type_id]
    except KeyError:
        raise GraphError(f"unknown node type {type_id!r} (known: {', '.join(sorted(_SCHEMAS))})") from None


def canonical_type(type_id: str) -> str:
    """The current id for ``type_id`` (follows legacy aliases)."""
    load_builtin_nodes()
    return _ALIASES.get(type_id, type_id)


def all_schemas() -> list[NodeSchema]:
    """Every registered node type, sorted by category then title."""
    load_builtin_nodes()
    return sorted(_SCHEMAS.values(), key=lambda s: (s.category, s.title))


def builtin_schemas() -> list[NodeSchema]:
    """The built-in node types only, sorted by category then title (docs/nodes.md)."""
    load_builtin_nodes()
    return [s for s in all_schemas() if s.type_id in _BUILTIN]


def origin(type_id: str) -> str:
    """Where a type came from: ``builtin``, ``entry point NAME (VALUE)``, ``file PATH``
    or ``""`` (registered by code)."""
    load_builtin_nodes()
    return _ORIGINS.get(_ALIASES.get(type_id, type_id), "")


def plugin_failures() -> list[PluginFailure]:
    """The plugins that were skipped, each with its one-line reason."""
    load_builtin_nodes()
    return list(_FAILURES)


_loaded = False      # every module imported
_loading = False     # the loading thread is inside (a module it imports may ask for a schema)


def load_builtin_nodes() -> None:
    """Import the built-in node modules, then the plugins (once).  Another
    thread asking meanwhile waits until both are loaded."""
    global _loaded, _loading, _source
    if _loaded:
        return
    with _lock:
        if _loaded or _loading:
            return
        _loading = True
        try:
            _source = "builtin"
            try:
                from .library import builtin  # noqa: F401  (registers on import)
            finally:
                _source = None
            if os.environ.get("NEUCOMP_NO_PLUGINS", "").strip() in ("", "0"):
                for source, load in _plugin_sources():
                    _load_plugin(source, load)
        finally:
            _loaded, _loading = True, False


def user_node_dirs() -> list[str]:
    """The user node folders: ``$NEUCOMP_NODE_PATH``'s, else ``~/.config/neucomp/nodes``."""
    env = os.environ.get("NEUCOMP_NODE_PATH")
    if env is not None:
        return [d for d in env.split(os.pathsep) if d]
    config = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return [os.path.join(config, "neucomp", "nodes")]


def _plugin_sources() -> Iterable[tuple[str, Callable[[], Any]]]:
    """(source, loader) of every plugin: entry points first, then the folders' files."""
    try:
        from importlib.metadata import entry_points
        eps = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name)
    except Exception as exc:             # noqa: BLE001 - a broken installed distribution must not stop the app
        _fail(f"entry points {ENTRY_POINT_GROUP}", exc)
        eps = []
    for ep in eps:
        yield f"entry point {ep.name} ({ep.value})", lambda ep=ep: _call_entry(ep.load())
    for folder in user_node_dirs():
        try:
            names = sorted(n for n in os.listdir(folder) if n.endswith(".py") and not n.startswith(("_", ".")))
        except FileNotFoundError:
            continue
        except OSError as exc:
            _fail(f"folder {folder}", exc)
            continue
        for name in names:
            path = os.path.join(folder, name)
            yield f"file {path}", lambda path=path: _import_file(path)


def _call_entry(obj: Any) -> None:
    """An entry point's object: a module has registered on import; a function is
    called, and the schemas it returns (if any) are registered."""
    import types
    if isinstance(obj, types.ModuleType):
        return
    if not callable(obj):
        raise ValueError(f"the entry point names a {type(obj).__name__}, not a module or a function")
    out = obj()
    if isinstance(out, NodeSchema):
        out = [out]
    for s in out or ():
        if _SCHEMAS.get(getattr(s, "type_id", None)) is not s:
            register(s)


def _import_file(path: str) -> None:
    import importlib.util
    import sys
    stem = re.sub(r"\W", "_", os.path.splitext(os.path.basename(path))[0])
    name = f"neucomp_user_nodes.{stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise


def _load_plugin(source: str, load: Callable[[], Any]) -> None:
    global _source
    before_schemas, before_aliases = dict(_SCHEMAS), dict(_ALIASES)
    _source = source
    try:
        import contextlib
        import sys
        with contextlib.redirect_stdout(sys.stderr):     # a plugin's prints never mix into stdout (--json)
            load()
    except Exception as exc:             # noqa: BLE001 - a broken plugin is reported and skipped, never a crash
        for tid in set(_SCHEMAS) - set(before_schemas):
            _ORIGINS.pop(tid, None)
        _SCHEMAS.clear()
        _SCHEMAS.update(before_schemas)
        _ALIASES.clear()
        _ALIASES.update(before_aliases)
        _fail(source, exc)
    finally:
        _source = None


def _fail(source: str, exc: BaseException) -> None:
    text = " ".join(str(exc).split()) or type(exc).__name__
    reason = f"{type(exc).__name__}: {text}"
    if len(reason) > 300:
        reason = reason[:299] + "…"
    _FAILURES.append(PluginFailure(source, reason))
    log.warning("node plugin skipped: %s: %s", source, reason)
