"""The timeline's model side: the undo command of key edits, the key lists an edit
gives, the frames a node has keys on and the timeline's range (app/timeline.py is
the bar).  Frames are frame numbers; values are in each parameter's own unit
(mm, degrees, a factor)."""
from __future__ import annotations

import copy
import math
from typing import Any

from nodes.animation import Key
from nodes.graph import Graph

from .commands import GraphCommand

#: the timeline's range when the graph has neither keys nor a saved range (frames)
DEFAULT_RANGE = (1, 48)


def node_key_frames(graph, node_id: str | None) -> list[float]:
    """Every frame some parameter of ``node_id`` has a key on (sorted; [] for none)."""
    if node_id is None:
        return []
    return sorted({k.frame for keys in graph.animation.get(node_id, {}).values() for k in keys})


def frame_range(graph) -> tuple[int, int]:
    """The timeline's range: ``graph.ui['timeline']`` (first, last), else
    :data:`DEFAULT_RANGE` widened to cover every key of the graph."""
    ui = graph.ui.get("timeline")
    if isinstance(ui, dict):
        try:
            first, last = int(ui["first"]), int(ui["last"])
            if first <= last:
                return first, last
        except (KeyError, TypeError, ValueError):
            pass
    frames = [k.frame for params in graph.animation.values() for keys in params.values() for k in keys]
    first, last = DEFAULT_RANGE
    if frames:
        first, last = min(first, math.floor(min(frames))), max(last, math.ceil(max(frames)))
    return first, last


def keys_at(graph: Graph, node_id: str | None, frame: float) -> dict[str, Key]:
    """The keys of ``node_id`` at ``frame``, by parameter ({} for none)."""
    if node_id is None:
        return {}
    out = {}
    for name, keys in graph.animation.get(node_id, {}).items():
        k = next((k for k in keys if k.frame == frame), None)
        if k is not None:
            out[name] = k
    return out


def keys_set_at(graph: Graph, node_id: str, names: list[str], frame: float, interp: str) -> dict[str, list[Key]]:
    """Every key list of ``names`` with a key at ``frame`` holding the parameter's
    current value (a key already there keeps its interpolation; a new one: ``interp``)."""
    params = graph.nodes[node_id].params
    new = {}
    for name in names:
        old = graph.keys(node_id, name)
        at = next((k for k in old if k.frame == frame), None)
        new[name] = [k for k in old if k.frame != frame] + [Key(frame, copy.deepcopy(params[name]),
                                                                at.interp if at else interp)]
    return new


class SetKeysCommand(GraphCommand):
    """Replace the keys of parameters of one node: ``{param: [Key, ...]}`` (an empty
    list: not animated any more).  Undo gives back each parameter's keys, and the
    value of a parameter that was not animated before."""

    def __init__(self, graph: Graph, node_id: str, keys: dict[str, list], text: str | None = None) -> None:
        super().__init__(graph, text or f"Keys {node_id}.{', '.join(keys)}")
        self.node_id = node_id
        self.new = {name: list(k) for name, k in keys.items()}
        self.old: dict[str, list] = {}
        self.old_values: dict[str, Any] = {}

    def _do(self) -> None:
        node = self.graph.node(self.node_id)
        record = not self.old_values
        done: list[str] = []
        try:
            for name, keys in self.new.items():
                value = copy.deepcopy(node.params.get(name))
                old = self.graph.set_keys(self.node_id, name, keys)
                done.append(name)
                if record:
                    self.old[name], self.old_values[name] = old, value
        except Exception:
            for name in reversed(done):         # a refused key changes nothing
                self.graph.set_keys(self.node_id, name, self.old[name])
                self.graph.set_param(self.node_id, name, self.old_values[name])
            self.old, self.old_values = {}, {}
            raise

    def _undo(self) -> None:
        for name in reversed(list(self.old)):
            self.graph.set_keys(self.node_id, name, self.old[name])
            if not self.old[name]:
                self.graph.set_param(self.node_id, name, self.old_values[name])
