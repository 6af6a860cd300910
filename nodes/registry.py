"""The registry of node types.  Node modules call :func:`register` at import;
:func:`load_builtin_nodes` imports the built-in ones."""
from __future__ import annotations

from .errors import GraphError
from .schema import NodeSchema

_SCHEMAS: dict[str, NodeSchema] = {}
_ALIASES: dict[str, str] = {}


def register(schema: NodeSchema) -> NodeSchema:
    """Add a node type; its ``legacy_ids`` become aliases.  Returns the schema."""
    if schema.type_id in _SCHEMAS and _SCHEMAS[schema.type_id] is not schema:
        raise ValueError(f"node type {schema.type_id!r} is registered twice")
    for port in schema.inputs:
        if port.bypass_only and not (port.optional and port.name in schema.bypass.values()):
            raise ValueError(f"node type {schema.type_id!r}: input {port.name!r} is bypass_only, so it must be "
                             f"optional and passed by the bypass")
    _SCHEMAS[schema.type_id] = schema
    for old in schema.legacy_ids:
        _ALIASES[old] = schema.type_id
    return schema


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


_loaded = False


def load_builtin_nodes() -> None:
    """Import the built-in node modules (once)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    from .library import builtin  # noqa: F401  (registers on import)
