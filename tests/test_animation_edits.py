"""Editing keyframes through the graph (nodes/keyframes.py): set_keys, set_key,
remove_key and the current frame, checked against the analytic curves and the
graph file; bad input is refused naming node and parameter, changing nothing."""
from __future__ import annotations

import math

import pytest

from nodes.animation import Key, value_at
from nodes.errors import GraphError
from nodes.graph_file import graph_from_dict, graph_to_dict, load_graph
from nodes.keyframes import key_params
from resources import RESOURCES_DIR

DEFAULT = RESOURCES_DIR / "graphs" / "default.json"


@pytest.fixture
def graph():
    return load_graph(DEFAULT)


def test_linear_keys_give_the_analytic_value_at_the_current_frame(graph):
    events = []
    graph.events.subscribe(events.append)
    graph.go_to_frame(24)
    graph.set_key("object", "x", 1, -200.0, "linear")
    graph.set_key("object", "x", 48, 200.0)
    # frame 24 lies 23/47 of the way from key 1 to key 48
    assert graph.nodes["object"].params["x"] == pytest.approx(-200.0 + 400.0 * 23.0 / 47.0)
    assert [e.kind for e in events].count("keys_changed") == 2
    assert events[-1].kind == "param_changed" and events[-1].detail["param"] == "x"
    graph.go_to_frame(48)
    assert graph.nodes["object"].params["x"] == 200.0
    graph.go_to_frame(100)      # after the last key: the last value
    assert graph.nodes["object"].params["x"] == 200.0
    assert events[-1].kind == "frame_changed" and events[-1].detail == {"frame": 100}


def test_smooth_and_constant_segments_and_replacing_a_key(graph):
    graph.set_keys("object", "yaw", [Key(10, 90.0), Key(1, 0.0)])       # sorted on the way in
    assert [k.frame for k in graph.keys("object", "yaw")] == [1, 10]
    graph.go_to_frame(5.5)
    # two smooth keys: slopes 0 at both ends, so the middle is the mean
    assert graph.nodes["object"].params["yaw"] == pytest.approx(45.0)
    old = graph.set_key("object", "yaw", 1, 0.0, "constant")
    assert [k.interp for k in old] == ["smooth", "smooth"]
    assert graph.nodes["object"].params["yaw"] == 0.0
    graph.set_key("object", "yaw", 10, 30.0)          # the replaced key keeps its interpolation
    assert graph.keys("object", "yaw")[1] == Key(10, 30.0, "smooth")
    assert graph.remove_key("object", "yaw", 1)[0].frame == 1
    assert graph.keys("object", "yaw") == [Key(10, 30.0, "smooth")]
    graph.remove_key("object", "yaw", 10)
    assert "object" not in graph.animation      # nothing animated: no empty entries in the file
    assert "animation" not in graph_to_dict(graph)


def test_int_and_list_parameters(graph):
    graph.go_to_frame(2)
    graph.set_keys("object", "face_budget", [Key(1, 1000, "linear"), Key(4, 2001)])
    assert graph.nodes["object"].params["face_budget"] == round(1000 + 1001 / 3)
    graph.set_keys("object", "albedo", [Key(1, [0.0, 0.2, 0.4], "linear"), Key(3, [1.0, 0.2, 0.0])])
    assert graph.nodes["object"].params["albedo"] == pytest.approx([0.5, 0.2, 0.2])
    assert key_params(graph, "object")[:5] == ["x", "y", "z", "yaw", "scale"]      # then the animated ones
    assert set(key_params(graph, "object")) >= {"x", "y", "z", "yaw", "scale", "face_budget", "albedo"}
    assert key_params(graph, "blend") == ["shadow_gain", "reflection_gain"]       # a node's float parameters
    assert key_params(graph, "photo") == []


def test_keys_round_trip_through_the_graph_file(graph):
    graph.set_keys("object", "x", [Key(1, -100.0, "linear"), Key(48, 100.0, "smooth")])
    graph.set_key("camera", "pitch_deg", 12, 20.0, "constant")
    again = graph_from_dict(graph_to_dict(graph))
    assert again.animation == graph.animation
    for f in (1, 7.5, 24, 48):
        assert value_at(again.keys("object", "x"), f) == value_at(graph.keys("object", "x"), f)


@pytest.mark.parametrize("call, words", [
    (lambda g: g.set_key("nobody", "x", 1, 0.0), ["nobody"]),
    (lambda g: g.set_key("object", "colour", 1, 0.0), ["object", "colour", "only numbers"]),
    (lambda g: g.set_key("object", "wobble", 1, 0.0), ["object", "wobble"]),
    (lambda g: g.set_key("object", "x", math.nan, 0.0), ["object", "x", "frame"]),
    (lambda g: g.set_key("object", "x", True, 0.0), ["object", "x", "frame"]),
    (lambda g: g.set_key("object", "x", 1, math.inf), ["object", "x", "finite"]),
    (lambda g: g.set_key("object", "x", 1, "far"), ["object", "x"]),
    (lambda g: g.set_key("object", "scale", 3, 0.0), ["object", "scale", "frame 3", "minimum"]),
    (lambda g: g.set_key("object", "yaw", 1, 10.0, "bouncy"), ["object", "yaw", "interpolation"]),
    (lambda g: g.set_keys("object", "x", [Key(1, 0.0), Key(1.0, 5.0)]), ["object", "x", "two keys on frame 1"]),
    (lambda g: g.set_keys("object", "albedo", [Key(1, [0.1, 0.1, 0.1]), Key(2, [0.1])]), ["object", "albedo"]),
    (lambda g: g.remove_key("object", "x", 5), ["object", "x", "no key at frame 5"]),
])
def test_bad_keys_are_refused_naming_node_and_parameter(graph, call, words):
    graph.set_key("object", "x", 9, 10.0)
    before = graph_to_dict(graph)
    with pytest.raises(GraphError) as info:
        call(graph)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    assert graph_to_dict(graph) == before


def test_a_smooth_curve_out_of_range_at_the_current_frame_is_refused(graph):
    graph.go_to_frame(1.5)
    keys = [Key(0, 0.0), Key(1, 360.0), Key(2, 360.0), Key(3, 0.0)]
    # at 1.5 the segment 360 → 360 with slopes +180 and −180 rises above 360
    with pytest.raises(GraphError, match=r"node 'object' parameter 'yaw' at frame 1.5.*above the maximum"):
        graph.set_keys("object", "yaw", keys)
    assert graph.keys("object", "yaw") == []
    with pytest.raises(GraphError, match="finite"):
        graph.go_to_frame(math.inf)


def test_copies_keep_the_frame_and_removing_a_node_drops_its_keys(graph):
    graph.go_to_frame(7)
    graph.set_key("object", "x", 1, 3.0)
    assert graph.copy().frame == 7 and graph.copy().animation == graph.animation
    graph.remove_node("object")
    assert graph.animation == {}
