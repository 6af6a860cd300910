"""The options of a batch run that change the graph: ``--set`` assignments
(``NODE.PARAM=VALUE``, :func:`apply_assignments`), and the exporters'
``precision`` and ``layer_names`` for one run (``--float-layers``,
``--layer-names``: :func:`exporter_params`).  :mod:`nodes.batch` and
:mod:`nodes.sequence` use them; they are importable from :mod:`nodes.batch`
too.
"""
from __future__ import annotations

import contextlib
import json
import sys
from typing import Any, Iterable

from renderer.errors import InputError

from .errors import GraphError
from .graph import Graph


def parse_assignment(text: str) -> tuple[str, str, Any]:
    """Split a ``--set`` assignment.

    Parameters
    ----------
    text : str
        ``NODE.PARAM=VALUE``.

    Returns
    -------
    (node, param, value) : (str, str, object)
        The value is JSON when it parses as JSON (numbers, lists,
        true/false), otherwise the plain string.

    Raises
    ------
    GraphError
        ``text`` is not of that form.
    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise GraphError(f"--set {text!r}: expected NODE.PARAM=VALUE")
    target, raw = text.split("=", 1)
    node, param = target.split(".", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    except (ValueError, RecursionError):
        # json's own limits: integers of more than 4,300 digits, deep nesting
        raise GraphError(f"--set {text[:80]!r}…: the value is too large or too deeply nested") from None
    return node.strip(), param.strip(), value


def apply_assignments(graph: Graph, assignments: Iterable[str]) -> None:
    """Apply ``--set`` assignments to ``graph``.

    Parameters
    ----------
    graph : Graph
        Changed in place.
    assignments : iterable of str
        ``NODE.PARAM=VALUE`` each (:func:`parse_assignment`).  A parameter
        an older version of the node had (export_stack's ``half``) is set as
        its current equivalent, with a note on stderr.

    Raises
    ------
    GraphError
        An unknown node or parameter, or a value out of range; the message
        names the assignment.
    """
    from .library.io_nodes import retired_param
    for text in assignments:
        node, param, value = parse_assignment(text)
        if node not in graph.nodes:
            raise GraphError(f"--set {text!r}: the graph has no node '{node}' (nodes: {', '.join(sorted(graph.nodes))})")
        retired = None if graph.nodes[node].schema.param(param) else retired_param(graph.nodes[node].type, param, value)
        if retired is not None:       # an older version's parameter, still meaning what it meant
            param, value, note = retired
            print(f"neucomp: --set {text!r}: {note}", file=sys.stderr)
        try:
            graph.set_param(node, param, value)
        except GraphError as exc:
            raise GraphError(f"--set {text!r}: {exc}") from None


def check_layer_precision(layer_precision: str | None) -> str:
    """The default stack's precision for ``layer_precision`` (None: ``auto``).

    Raises
    ------
    InputError
        Not one of :data:`renderer.layer_stack.PRECISIONS`.
    """
    from renderer.layer_precision import PRECISIONS
    if layer_precision is None:
        return "auto"
    if layer_precision not in PRECISIONS:
        raise InputError(f"layer precision {layer_precision!r}: choose one of {', '.join(PRECISIONS)}")
    return layer_precision


@contextlib.contextmanager
def exporter_params(graph: Graph, exporters: list[str], **values):
    """Every exporter's parameters set to ``values`` for the block (a value of
    None leaves that parameter alone), put back after it: ``--float-layers``
    sets ``precision``, ``--layer-names`` sets ``layer_names``."""
    values = {k: v for k, v in values.items() if v is not None}
    old = {(ex, k): graph.nodes[ex].params[k] for ex in exporters for k in values}
    for (ex, k) in old:
        graph.set_param(ex, k, values[k])
    try:
        yield
    finally:
        for (ex, k), value in old.items():
            graph.set_param(ex, k, value)


def check_layer_names(layer_names: str | None) -> str | None:
    """``layer_names`` (None or one of :data:`renderer.layer_stack.LAYER_NAME_SCHEMES`).

    Raises
    ------
    InputError
        Any other value.
    """
    if layer_names is None:
        return None
    from renderer.layer_names import check_layer_names as check
    return check(layer_names, "--layer-names")
