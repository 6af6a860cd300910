"""Which inputs a node needs (issue 16 item 5): the engine names a required
input left unconnected (an error naming node and port) and an optional one
its type needs given what else is connected (the blend's colour and alpha
come as a pair, C∘A: alpha without colour drew the object black with no
warning).  Real blend and constant nodes, the real evaluator."""
from __future__ import annotations

import numpy as np
import pytest

from nodes.errors import NodeError
from nodes.evaluate import Evaluator, input_notes, missing_inputs
from nodes.graph import Graph


def _graph(*, alpha=True, colour=True) -> Graph:
    """background 0.5, an object alpha of 1 and colour 0.8: the composite is C where A = 1."""
    g = Graph()
    g.add_node("constant", "photo", {"value": [0.5], "width": 8, "height": 4})
    g.add_node("constant", "matte", {"value": [1.0], "width": 8, "height": 4})
    g.add_node("constant", "paint", {"value": [0.8], "width": 8, "height": 4})
    g.add_node("blend", "blend")
    g.connect("photo", "image", "blend", "background")
    if alpha:
        g.connect("matte", "mask", "blend", "alpha")
    if colour:
        g.connect("paint", "image", "blend", "colour")
    return g


def test_a_complete_blend_needs_nothing():
    g = _graph()
    assert missing_inputs(g, "blend") == {}
    ev = Evaluator(g)
    assert np.allclose(ev.value("blend", "composite"), 0.8)
    assert ev.last_report.runs["blend"].notes == []


def test_alpha_without_colour_is_named_and_noted_on_every_run():
    g = _graph(colour=False)
    missing = missing_inputs(g, "blend")
    assert list(missing) == ["colour"] and "'alpha'" in missing["colour"] and "black" in missing["colour"]
    ev = Evaluator(g)
    out = ev.value("blend", "composite")
    assert np.allclose(out, 0.0)              # what it draws: black, now with a note saying why
    note = "input 'colour' is not connected while 'alpha' is: the object is drawn black (C = 0)"
    assert note in ev.last_report.runs["blend"].notes
    ev.value("blend", "composite")            # from the cache: the note stays
    assert ev.last_report.runs["blend"].cached and note in ev.last_report.runs["blend"].notes
    # connecting it clears the note
    g.connect("paint", "image", "blend", "colour")
    assert missing_inputs(g, "blend") == {} and input_notes(g, "blend") == []


def test_colour_without_alpha_is_named():
    g = _graph(alpha=False)
    assert list(missing_inputs(g, "blend")) == ["alpha"]
    ev = Evaluator(g)
    assert np.allclose(ev.value("blend", "composite"), 0.5)   # the colour is not drawn
    assert any("input 'alpha'" in n for n in ev.last_report.runs["blend"].notes)


def test_nothing_but_the_background_is_fine():
    # the default graph before an object exists: the composite is the photo
    g = _graph(alpha=False, colour=False)
    assert missing_inputs(g, "blend") == {}
    ev = Evaluator(g)
    assert np.allclose(ev.value("blend", "composite"), 0.5)
    assert ev.last_report.runs["blend"].notes == []


def test_a_missing_required_input_is_named_and_refused():
    g = _graph()
    g.disconnect("blend", "background")
    assert list(missing_inputs(g, "blend")) == ["background"]
    assert input_notes(g, "blend") == []          # not a note: an error
    with pytest.raises(NodeError) as err:
        Evaluator(g).value("blend", "composite")
    assert err.value.node_id == "blend" and err.value.port == "background"


def test_a_bypassed_blend_needs_only_what_it_passes():
    g = _graph(colour=False)
    g.set_bypass("blend", True)
    assert missing_inputs(g, "blend") == {}
    g.disconnect("blend", "background")
    assert list(missing_inputs(g, "blend")) == ["background"]


def test_source_nodes_need_nothing():
    g = _graph()
    for node_id in ("photo", "matte", "paint"):
        assert missing_inputs(g, node_id) == {}
