"""Errors of the node-graph engine.  All derive from the project's
:class:`renderer.errors.NeucompError`, so the CLI and the app can show one
clear message for any of them."""
from __future__ import annotations

from renderer.errors import NeucompError


class GraphError(NeucompError):
    """An edit or a graph that breaks the engine's rules (unknown node type,
    bad link, cycle, parameter out of range ...).  ``field`` is a dotted path
    such as ``nodes.render.params.samples`` when one is known."""

    def __init__(self, message: str, *, field: str | None = None):
        super().__init__(message)
        self.field = field


class GraphFileError(GraphError):
    """A graph file that cannot be loaded; the message names the file and field."""


class NodeError(NeucompError):
    """A failure inside one node's evaluation.

    Attributes
    ----------
    node_id, node_type : str
        The failing node.
    port : str or None
        The offending input port or parameter, when known.
    """

    def __init__(self, node_id: str, node_type: str, message: str, *, port: str | None = None):
        where = f"node '{node_id}' ({node_type})"
        if port:
            where += f", input '{port}'"
        super().__init__(f"{where}: {message}")
        self.node_id = node_id
        self.node_type = node_type
        self.port = port
        self.reason = message


class PortValueError(NeucompError):
    """Raised by a node's ``execute`` to say that one input is unusable;
    the engine turns it into a :class:`NodeError` naming that port."""

    def __init__(self, port: str, message: str):
        super().__init__(message)
        self.port = port
