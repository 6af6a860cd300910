"""The app under random edits (issue 20 item 8).

A hypothesis state machine drives the main window on the generic demo graph
(``test_app_support.GENERIC_GRAPH``: photo → blend → viewer, SH light,
export; no renderer, so an evaluation is a few tens of milliseconds) with
random edits made the way the UI makes them: the node editor's methods
(add a node, link two ports, delete the selected node, duplicate it) and the
undo commands the editor and the properties panel push through
``Document.execute`` (set a parameter to a random value its schema accepts,
bypass, move), and the window's own override actions (set a constant
override that fits the port, clear it).  Every edit must be accepted (the
machine only picks edits the graph allows: ``Graph.check_link`` for links,
the schema's ``bypass`` for bypass) and be one undo step.

After every step: the graph file text loads back (``loads_graph``) and
dumps again to the same bytes; the node editor draws exactly the graph's
nodes, links, positions, bypass and overrides; no edit was refused and no
undo or redo raised.  Now and then a few steps are undone and redone, which
must give back the same bytes.  At the end of each run: undo everything
gives the loaded graph byte for byte (and its image), redo everything gives
the bytes of the last edit, and the viewer's image, evaluated with a fresh
``Evaluator`` on the document's graph, equals the one evaluated right after
the last edit.

6 runs of up to 80 steps (hypothesis picks each run's length and replays
some): about 400 edits, 20 to 30 s on a 2-core machine; ``NEUCOMP_FUZZ_RUNS``
and ``NEUCOMP_FUZZ_STEPS`` make the search longer.
"""
from __future__ import annotations

import os
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule, run_state_machine_as_test

from test_app_support import boxes, generic_graph, make_window, state_dir, wait, window  # noqa: F401  (fixtures)

from PySide6.QtCore import QPointF
from PySide6.QtWidgets import QApplication

from app import errors_ui, scene
from app.commands import DisconnectCommand, SetBypassCommand, SetParamsCommand, SetUiCommand
from nodes.errors import NodeError
from nodes.evaluate import Evaluator, OutputCache
from nodes.graph_file import dumps_graph, loads_graph
from nodes.registry import get_schema
from nodes.types import PortType
from renderer.errors import NeucompError

pytestmark = [pytest.mark.gui, pytest.mark.slow]

#: 6 runs of up to 80 steps in the suite; NEUCOMP_FUZZ_RUNS=N (and NEUCOMP_FUZZ_STEPS) for a
#: longer search, e.g. 50 runs before a release
RUNS = int(os.environ.get("NEUCOMP_FUZZ_RUNS", "6"))
STEPS = int(os.environ.get("NEUCOMP_FUZZ_STEPS", "80"))
#: adding and duplicating stop here (a bigger graph only makes each step slower)
MAX_NODES = 25

#: node types a random "add" picks: every built-in type that needs neither a
#: network model nor the PRT renderer (those are covered by their own tests)
ADD_TYPES = ("blend", "constant", "extract_layer", "load_image", "load_stack", "relight", "sh_light",
             "viewer", "save_image", "export_stack", "camera", "raw_shadow", "raw_reflection")
#: values for path and free-text parameters: a real photo, nothing, a missing file
PATHS = ("", "$RESOURCES/demo/photo.png", "no_such_file.png")
TEXTS = ("", "colour", "composite", "shadow")
#: constant overrides that fit each port type (load_override)
CONSTANT_LENGTHS = {PortType.IMAGE: (1, 3), PortType.MASK: (1,), PortType.SH: (9,), PortType.SH_RGB: (27,)}
#: a constant node's picture is kept small (the schema allows 16384²): evaluation stays fast
SIZE_PARAMS = {("constant", "width"), ("constant", "height")}


def _numbers(lo, hi, default_span=10.0):
    lo = -default_span if lo is None else lo
    hi = default_span if hi is None else hi
    return st.floats(min_value=float(lo), max_value=float(hi), allow_nan=False, allow_infinity=False)


def param_value(type_id: str, param) -> st.SearchStrategy:
    """A value ``param`` accepts (its kind, range, choices and length)."""
    k = param.kind
    if k == "bool":
        return st.booleans()
    if k == "choice":
        return st.sampled_from(param.choices)
    if k == "path":
        return st.sampled_from(PATHS)
    if k == "str":
        return st.sampled_from(TEXTS)
    if k == "int":
        lo = int(param.minimum) if param.minimum is not None else -1000
        hi = int(param.maximum) if param.maximum is not None else 1000
        if (type_id, param.name) in SIZE_PARAMS:
            hi = min(hi, 64)
        return st.integers(lo, hi)
    if k == "float":
        return _numbers(param.minimum, param.maximum)
    # floats: the declared length, else 0 to 27 numbers (9 and 27 are the SH sizes)
    size = st.just(param.length) if param.length is not None else st.sampled_from((0, 1, 3, 9, 27))
    return size.flatmap(lambda n: st.lists(_numbers(param.minimum, param.maximum), min_size=n, max_size=n))


def viewer_image(graph):
    """The viewer's image evaluated from scratch (own cache, no threads), or
    the error that stopped it, or None when the graph has no viewer."""
    target = scene.viewer_target(graph)
    if target is None:
        return None
    try:
        return Evaluator(graph, cache=OutputCache(), parallel=False).value(*target)
    except NodeError as exc:
        return f"{type(exc).__name__}: {exc}"
    except NeucompError as exc:
        return f"{type(exc).__name__}: {exc}"


def same_image(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and np.allclose(a, b, rtol=0.0, atol=1e-6))
    return a == b


class Stats:
    runs = 0
    edits = 0
    kinds: dict[str, int] = {}


def make_machine(window, graph_path, hook_calls):
    class RandomEdits(RuleBasedStateMachine):
        def __init__(self) -> None:
            super().__init__()
            self.w = window
            assert window.load_template(graph_path, demo=True)
            self.doc = window.doc
            self.ed = window.editor
            self.loaded = self.doc.loaded_text
            assert dumps_graph(self.doc.graph) == self.loaded
            self.loaded_image = viewer_image(self.doc.graph)
            self.refusals: list[tuple[str, str]] = []
            self.doc.refused.connect(self._refused)
            self.edits = 0
            Stats.runs += 1

        def _refused(self, title, message):
            self.refusals.append((title, message))

        @property
        def g(self):
            return self.doc.graph

        def ids(self):
            return sorted(self.g.nodes)

        def done(self, kind: str, ok=True) -> None:
            """One accepted edit: one more undo step."""
            assert ok is not False, f"{kind} refused: {self.refusals}"
            assert not self.refusals, self.refusals
            self.edits += 1
            Stats.edits += 1
            Stats.kinds[kind] = Stats.kinds.get(kind, 0) + 1
            assert self.doc.undo_stack.count() == self.edits
            assert self.doc.undo_stack.index() == self.edits
            QApplication.processEvents()   # the evaluation service, the panels: as after a user's edit

        # ------------------------------------------------------------- edits
        @precondition(lambda self: self.g.nodes)
        @rule(data=st.data())
        def set_param(self, data):
            node_id = data.draw(st.sampled_from(self.ids()), "node")
            node = self.g.nodes[node_id]
            if not node.schema.params:
                return
            param = data.draw(st.sampled_from(node.schema.params), "param")
            value = data.draw(param_value(node.type, param), "value")
            self.ed.select([node_id])      # the properties panel shows the node while it changes
            self.done("param", self.doc.execute(SetParamsCommand(self.g, node_id, {param.name: value})))
            assert self.g.nodes[node_id].params[param.name] == param.coerce(value, "")

        @precondition(lambda self: any(n.schema.bypass for n in self.g.nodes.values()))
        @rule(data=st.data())
        def toggle_bypass(self, data):
            able = [n for n in self.ids() if self.g.nodes[n].schema.bypass]
            node_id = data.draw(st.sampled_from(able), "node")
            on = not self.g.nodes[node_id].bypass
            self.done("bypass", self.doc.execute(SetBypassCommand(self.g, {node_id: on})))
            assert self.g.nodes[node_id].bypass == on

        def _constant_ports(self):
            return [(n, p.name, p.type) for n in self.ids() for p in self.g.nodes[n].schema.outputs
                    if p.type in CONSTANT_LENGTHS]

        @precondition(lambda self: self._constant_ports())
        @rule(data=st.data())
        def set_constant_override(self, data):
            node_id, port, ptype = data.draw(st.sampled_from(self._constant_ports()), "port")
            n = data.draw(st.sampled_from(CONSTANT_LENGTHS[ptype]), "length")
            values = data.draw(st.lists(_numbers(-4.0, 4.0), min_size=n, max_size=n), "values")
            self.done("override", self.w.set_override_constant(node_id, port, values))
            assert self.g.nodes[node_id].overrides[port].value == values

        def _overridden(self):
            return [(n, p) for n in self.ids() for p in sorted(self.g.nodes[n].overrides)]

        @precondition(lambda self: self._overridden())
        @rule(data=st.data())
        def clear_override(self, data):
            node_id, port = data.draw(st.sampled_from(self._overridden()), "override")
            self.done("clear override", self.w.clear_override(node_id, port))
            assert port not in self.g.nodes[node_id].overrides

        @precondition(lambda self: len(self.g.nodes) < MAX_NODES)
        @rule(data=st.data(), type_id=st.sampled_from(ADD_TYPES),
              x=st.integers(-3000, 3000), y=st.integers(-3000, 3000))
        def add_node(self, data, type_id, x, y):
            # with one node selected the editor links the new node after it (as the UI does)
            sel = data.draw(st.sampled_from([None] + self.ids()), "selected")
            self.ed.select([] if sel is None else [sel])
            before = set(self.g.nodes)
            node_id = self.ed.add_node(type_id, QPointF(x, y))
            self.done("add", node_id is not None)
            assert set(self.g.nodes) == before | {node_id} and self.g.nodes[node_id].type == get_schema(type_id).type_id

        @precondition(lambda self: 0 < len(self.g.nodes) < MAX_NODES)
        @rule(data=st.data())
        def duplicate(self, data):
            node_id = data.draw(st.sampled_from(self.ids()), "node")
            self.ed.select([node_id])
            before = len(self.g.nodes)
            self.ed.duplicate_selected()
            self.done("duplicate", len(self.g.nodes) == before + 1)

        def _links_possible(self):
            g = self.g
            out = []
            for src in self.ids():
                for op in g.nodes[src].schema.outputs:
                    for dst in self.ids():
                        for ip in g.nodes[dst].schema.inputs:
                            if g.links.get((dst, ip.name)) != (src, op.name) \
                                    and g.check_link(src, op.name, dst, ip.name) is None:
                                out.append((src, op.name, dst, ip.name))
            return out

        @precondition(lambda self: len(self.g.nodes) >= 2)
        @rule(data=st.data())
        def connect(self, data):
            links = self._links_possible()
            if not links:
                return
            src, sport, dst, dport = data.draw(st.sampled_from(links), "link")
            self.done("connect", self.ed.try_connect(src, sport, dst, dport))
            assert self.g.links[(dst, dport)] == (src, sport)

        @precondition(lambda self: self.g.links)
        @rule(data=st.data())
        def disconnect(self, data):
            key = data.draw(st.sampled_from(sorted(self.g.links)), "input")
            self.done("disconnect", self.doc.execute(DisconnectCommand(self.g, [key])))
            assert key not in self.g.links

        @precondition(lambda self: self.g.nodes)
        @rule(data=st.data(), dx=st.integers(-400, 400), dy=st.integers(-400, 400))
        def move(self, data, dx, dy):
            # what the editor pushes at the release of a drag (NodeEditor._commit_moves)
            node_id = data.draw(st.sampled_from(self.ids()), "node")
            item = self.ed.nodes[node_id]
            old = self.g.ui.get("positions") if isinstance(self.g.ui.get("positions"), dict) else {}
            new = {k: list(v) for k, v in old.items()}
            new[node_id] = [round(item.pos().x() + dx, 1), round(item.pos().y() + dy, 1)]
            self.done("move", self.doc.execute(SetUiCommand(self.g, "positions", new, f"Move {node_id}")))
            assert (item.pos().x(), item.pos().y()) == tuple(new[node_id])

        @precondition(lambda self: self.g.nodes)
        @rule(data=st.data())
        def delete(self, data):
            node_id = data.draw(st.sampled_from(self.ids()), "node")
            self.ed.select([node_id])
            self.ed.delete_selected()
            self.done("delete", node_id not in self.g.nodes)

        # ------------------------------------------------------- not edits
        @precondition(lambda self: self.edits > 0)
        @rule(data=st.data())
        def undo_and_redo_some(self, data):
            k = data.draw(st.integers(1, min(self.edits, 8)), "steps")
            before = dumps_graph(self.g)
            for _ in range(k):
                self.doc.undo_stack.undo()
            QApplication.processEvents()
            for _ in range(k):
                self.doc.undo_stack.redo()
            assert dumps_graph(self.g) == before
            assert self.doc.undo_stack.index() == self.edits
            QApplication.processEvents()

        # ------------------------------------------------------- invariants
        @invariant()
        def file_text_loads_back(self):
            text = dumps_graph(self.g)
            again = loads_graph(text, source="edited.json")
            assert dumps_graph(again) == text

        @invariant()
        def editor_draws_the_graph(self):
            g, ed = self.g, self.ed
            assert set(ed.nodes) == set(g.nodes)
            assert {k: (link.src.node.node_id, link.src.name) for k, link in ed.links.items()} == g.links
            positions = g.ui.get("positions", {})
            for node_id, item in ed.nodes.items():
                node = g.nodes[node_id]
                assert item.bypassed == node.bypass
                assert {p for p, o in item.outputs.items() if o.overridden} == set(node.overrides)
                if node_id in positions:
                    assert [item.pos().x(), item.pos().y()] == positions[node_id]

        @invariant()
        def nothing_failed(self):
            assert not self.refusals, self.refusals
            assert not hook_calls, hook_calls[0]

        # ------------------------------------------------------- the end
        def teardown(self):
            try:
                doc = self.doc
                edited = dumps_graph(doc.graph)
                edited_image = viewer_image(doc.graph)
                assert doc.undo_stack.count() == self.edits
                while doc.undo_stack.canUndo():
                    doc.undo_stack.undo()
                assert dumps_graph(doc.graph) == self.loaded
                assert not doc.is_modified()
                assert same_image(viewer_image(doc.graph), self.loaded_image)
                while doc.undo_stack.canRedo():
                    doc.undo_stack.redo()
                assert dumps_graph(doc.graph) == edited
                assert same_image(viewer_image(doc.graph), edited_image)
                self.editor_draws_the_graph()
                assert not hook_calls, hook_calls[0]
                wait(self.w)   # the window's evaluation settles before the next run reloads
            finally:
                self.doc.refused.disconnect(self._refused)

    return RandomEdits


def test_random_edits_undo_and_redo(window, generic_graph, boxes, monkeypatch, capsys):
    hook_calls = []
    # an undo or redo that raises is caught by GraphCommand._guard and handed
    # to the excepthook's dialog: record it instead
    monkeypatch.setattr(errors_ui, "_hook", lambda *exc: hook_calls.append(exc))
    Stats.runs, Stats.edits, Stats.kinds = 0, 0, {}
    t0 = time.perf_counter()
    run_state_machine_as_test(
        make_machine(window, generic_graph, hook_calls),
        settings=settings(max_examples=RUNS, stateful_step_count=STEPS, deadline=None, database=None,
                          suppress_health_check=list(HealthCheck)))
    elapsed = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\nrandom edits: {Stats.edits} edits in {Stats.runs} runs, {elapsed:.1f} s; "
              + ", ".join(f"{k} {v}" for k, v in sorted(Stats.kinds.items())))
    assert not [c for c in boxes.calls if c[0] in ("critical", "warning")], boxes.calls
    assert Stats.edits >= RUNS * STEPS // 4   # the machine did edit (runs are of random length)
