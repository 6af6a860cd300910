"""Editing a graph's keyframes, and its current frame (the API behind
:meth:`nodes.graph.Graph.set_keys`, ``set_key``, ``remove_key`` and ``go_to_frame``).

Keys are :class:`nodes.animation.Key` (frame number, value in the parameter's
own unit: mm, degrees, a factor …, and the interpolation of the segment after
it).  Every edit is checked before anything changes: the node exists, the
parameter is numeric (:data:`nodes.animation.ANIMATABLE_KINDS`), frames and
values are finite, a value lies in the parameter's range, two keys never share
a frame.  An edit emits a ``keys_changed`` :class:`~nodes.events.GraphEvent`.

The **current frame** (``Graph.frame``; None until the app or a caller sets
one) is what the app shows: :func:`go_to_frame` sets every animated parameter
to its value there with :func:`nodes.animation.apply_frame`, as batch replay
(:mod:`nodes.sequence`) does for each frame of a shot, so the parameters of
the graph *are* the graph at that frame: an evaluation of the graph (or of a
copy) is the frame.  After a key edit the edited parameter is set to its
value at the current frame again.
"""
from __future__ import annotations

import math
from typing import Any, Iterable

from .animation import ANIMATABLE_KINDS, INTERPOLATIONS, MAX_KEYS, Key, apply_frame, kind_value_at
from .errors import GraphError
from .events import GraphEvent

__all__ = ["KEY_PARAMS", "animatable", "check_key", "key_params", "set_keys", "frame_value", "go_to_frame"]

#: The parameters a "set key" keys on a node of these types (others: every ``float``
#: parameter), besides those already animated.
KEY_PARAMS = {"object": ("x", "y", "z", "yaw", "scale"),
              "camera": ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg"),
              "sh_light": ("yaw_deg", "intensity"),
              "load_image": ()}     # its size limit is not a picture's parameter


def _field(node_id: str, name: str) -> str:
    return f"animation.{node_id}.{name}"


def animatable(graph, node_id: str, name: str):
    """The schema :class:`~nodes.schema.Param` of ``node_id.name`` if it can be keyed.

    Raises
    ------
    GraphError
        No such node, no such parameter, or one that is not a number
        (kinds ``float``, ``int``, ``floats``), naming node and parameter.
    """
    node = graph.node(node_id)
    param = node.schema.param(name)
    if param is None:
        known = ", ".join(p.name for p in node.schema.params if p.kind in ANIMATABLE_KINDS) or "none"
        raise GraphError(f"node '{node_id}' ({node.type}) has no parameter '{name}' (animatable: {known})",
                         field=_field(node_id, name))
    if param.kind not in ANIMATABLE_KINDS:
        raise GraphError(f"node '{node_id}' parameter '{name}' is a {param.kind}; only numbers can be animated",
                         field=_field(node_id, name))
    return param


def check_key(graph, node_id: str, name: str, frame: Any, value: Any, interp: str = "smooth") -> Key:
    """A checked :class:`Key` of ``node_id.name``: ``frame`` a finite number (frames),
    ``value`` what the parameter accepts (its kind and range), ``interp`` one of
    :data:`nodes.animation.INTERPOLATIONS`.

    Raises
    ------
    GraphError
        Naming node, parameter and frame, and what was wrong.
    """
    param = animatable(graph, node_id, name)
    where = f"node '{node_id}' parameter '{name}'"
    if isinstance(frame, bool) or not isinstance(frame, (int, float)) or not math.isfinite(frame):
        raise GraphError(f"{where}: a key's frame must be a finite number, got {frame!r:.40}",
                         field=_field(node_id, name))
    if interp not in INTERPOLATIONS:
        raise GraphError(f"{where}: interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interp!r:.40}",
                         field=_field(node_id, name))
    if isinstance(frame, float) and frame.is_integer():
        frame = int(frame)
    try:
        value = param.coerce(value, f"{where} at frame {frame:g}")
    except GraphError as exc:
        raise GraphError(str(exc), field=_field(node_id, name)) from None
    return Key(frame, value, interp)


def key_params(graph, node_id: str) -> list[str]:
    """The parameters a "set key" on ``node_id`` keys: :data:`KEY_PARAMS` of its type
    (else every ``float`` parameter), and every parameter already animated."""
    node = graph.node(node_id)
    names = KEY_PARAMS.get(node.type)
    if names is None:
        names = tuple(p.name for p in node.schema.params if p.kind == "float")
    out = [n for n in names if node.schema.param(n) is not None]
    out += [n for n in sorted(graph.animation.get(node_id, {})) if n not in out]
    return out


def frame_value(graph, node_id: str, name: str, keys: list[Key], frame: float):
    """The value ``keys`` give ``node_id.name`` at ``frame`` (an ``int`` parameter rounded),
    as :func:`nodes.animation.apply_frame` sets it."""
    return kind_value_at(graph.node(node_id).schema.param(name).kind, keys, frame)


def set_keys(graph, node_id: str, name: str, keys: Iterable[Key] | None) -> list[Key]:
    """Replace every key of ``node_id.name`` (an empty list or None: not animated any more);
    returns the keys it had (a new list).

    At the current frame (``graph.frame`` not None) the parameter is then set to
    its value there (a ``param_changed`` event), and that value must lie in the
    parameter's range (a smooth curve may overshoot its keys).

    Raises
    ------
    GraphError
        A bad key (:func:`check_key`), two keys on one frame, keys of a list
        parameter of different lengths, more than ``MAX_KEYS``, or a value out
        of range at the current frame; the graph is left as it was.
    """
    param = animatable(graph, node_id, name)
    checked = [check_key(graph, node_id, name, k.frame, k.value, k.interp) for k in (keys or [])]
    checked.sort(key=lambda k: k.frame)
    where = f"node '{node_id}' parameter '{name}'"
    frames = [k.frame for k in checked]
    if len(set(frames)) != len(frames):
        dup = next(f for f in frames if frames.count(f) > 1)
        raise GraphError(f"{where}: two keys on frame {dup:g}", field=_field(node_id, name))
    if len(checked) > MAX_KEYS:
        raise GraphError(f"{where}: at most {MAX_KEYS} keys, got {len(checked)}", field=_field(node_id, name))
    if param.kind == "floats" and len({len(k.value) for k in checked}) > 1:
        raise GraphError(f"{where}: every key needs the same number of values", field=_field(node_id, name))
    now = None
    if checked and graph.frame is not None:
        now = frame_value(graph, node_id, name, checked, graph.frame)
        try:
            now = param.coerce(now, f"{where} at frame {graph.frame:g}")
        except GraphError as exc:
            raise GraphError(str(exc), field=_field(node_id, name)) from None
    params = graph.animation.setdefault(node_id, {})
    old = list(params.get(name, []))
    if checked:
        params[name] = checked
    else:
        params.pop(name, None)
        if not params:
            graph.animation.pop(node_id, None)
    graph.events.emit(GraphEvent("keys_changed", node_id, {"param": name, "keys": len(checked)}))
    if now is not None:
        graph.set_param(node_id, name, now)
    return old


def go_to_frame(graph, frame: float) -> dict[tuple[str, str], Any]:
    """Make ``frame`` the graph's current frame: every animated parameter set to its
    value there (:func:`nodes.animation.apply_frame`); returns what was set.

    Raises
    ------
    GraphError
        ``frame`` not a finite number; a value out of its parameter's range at
        ``frame`` (naming node, parameter and frame; the parameters before it
        in the graph's order are set).
    """
    if isinstance(frame, bool) or not isinstance(frame, (int, float)) or not math.isfinite(frame):
        raise GraphError(f"the current frame must be a finite number, got {frame!r:.40}")
    graph.frame = frame
    try:
        return apply_frame(graph, frame)
    finally:
        graph.events.emit(GraphEvent("frame_changed", None, {"frame": frame}))
