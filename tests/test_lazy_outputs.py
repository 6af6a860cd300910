"""Lazy outputs (``Port.lazy``, ``ExecContext.wants``): a node leaves out what nothing in the
evaluation pulls, runs again when a later evaluation pulls it, and the PRT Render node's object
masks, left out of a drag frame's composite, change nothing in it."""
from __future__ import annotations

import numpy as np
import pytest

from nodes.errors import GraphError
from nodes.evaluate import Evaluator, pulled_ports
from nodes.graph import Graph
from nodes.registry import get_schema, register
from nodes.schema import NodeSchema, Port
from nodes.types import PortType

RUNS: list[frozenset | None] = []


def _two(ctx, inputs, params):
    RUNS.append(ctx.wanted)
    out = {"cheap": np.ones((2, 2, 1), np.float32)}
    if ctx.wants("dear"):
        out["dear"] = np.full((2, 2, 1), 2.0, np.float32)
    return out


def _use(ctx, inputs, params):
    return {"image": inputs["image"] * np.float32(3.0)}


def _register_once():
    try:
        get_schema("t_lazy_two")
        return
    except GraphError:
        pass
    register(NodeSchema("t_lazy_two", "Two", "Test", "a cheap and a dear output", _two,
                        outputs=(Port("cheap", PortType.MASK, ""), Port("dear", PortType.MASK, "", lazy=True))))
    register(NodeSchema("t_lazy_use", "Use", "Test", "times three", _use,
                        inputs=(Port("image", PortType.MASK, ""),), outputs=(Port("image", PortType.MASK, ""),)))


@pytest.fixture()
def graph():
    _register_once()
    g = Graph()
    g.add_node("t_lazy_two", "two")
    g.add_node("t_lazy_use", "a")
    g.add_node("t_lazy_use", "b")
    g.connect("two", "cheap", "a", "image")
    g.connect("two", "dear", "b", "image")
    RUNS.clear()
    return g


def test_a_lazy_output_is_made_only_when_pulled(graph):
    ev = Evaluator(graph)
    assert float(ev.value("a", "image")[0, 0, 0]) == 3.0
    assert RUNS == [frozenset()]                       # nothing pulled "dear": left out
    assert "dear" not in ev.last_values["two"]
    # a later evaluation that pulls it runs the node again (the cached run lacks it) ...
    assert float(ev.value("b", "image")[0, 0, 0]) == 6.0
    assert RUNS == [frozenset(), frozenset({"dear"})]
    # ... and then both come from the cache
    ev.evaluate([("a", "image"), ("b", "image"), ("two", "dear")])
    assert len(RUNS) == 2


def test_a_bare_node_target_pulls_every_output(graph):
    out = Evaluator(graph).evaluate(["two"])["two"]
    assert set(out) == {"cheap", "dear"} and RUNS == [frozenset({"dear"})]


def test_pulled_ports_follow_links_and_bypass(graph):
    assert pulled_ports(graph, [("a", "image")]) == {"a": {"image"}, "two": {"cheap"}}
    assert pulled_ports(graph, [("a", "image"), ("b", "image")])["two"] == {"cheap", "dear"}


@pytest.mark.gl
def test_the_render_leaves_the_masks_out_of_a_composite_and_makes_them_when_pulled():
    from nodes.frame_cache import FrameCache
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    g = load_graph(RESOURCES_DIR / "graphs" / "several_objects.json")
    ev = Evaluator(g, cache=FrameCache())
    composite = ev.value("blend", "composite")
    assert "masks" not in ev.last_values["render"]
    assert ev.last_values["render"]["rendered"].object_masks is None
    masks = ev.value("render", "masks")
    assert sorted(k for k in masks if k.startswith("mask_")) == ["mask_mug", "mask_sphere", "mask_teapot"]
    alpha = ev.value("render", "alpha")
    total = sum(masks[k] for k in masks if k.startswith("mask_"))
    np.testing.assert_allclose(total, alpha, atol=1e-6)          # the mattes sum to alpha
    # with the masks drawn, the composite is the same floats
    np.testing.assert_array_equal(ev.value("blend", "composite"), composite)


KEYS: list[dict] = []


def _keys(ctx, inputs, params):
    KEYS.append(dict(ctx.input_keys))
    return {"image": inputs["image"]}


def test_a_node_reads_its_inputs_cache_keys(graph):
    """``ExecContext.input_keys``: the key of each connected input's value, the same for the
    same value, whatever the node's own parameters (SH Lighting keeps its estimates by them)."""
    try:
        get_schema("t_keys")
    except GraphError:
        from nodes.schema import Param
        register(NodeSchema("t_keys", "Keys", "Test", "records its input keys", _keys,
                            inputs=(Port("image", PortType.MASK, ""),), outputs=(Port("image", PortType.MASK, ""),),
                            params=(Param("k", "float", 0.0, "a parameter"),)))
    graph.add_node("t_keys", "keys")
    graph.connect("a", "image", "keys", "image")
    KEYS.clear()
    ev = Evaluator(graph)
    ev.value("keys", "image")
    graph.set_param("keys", "k", 1.0)                 # its own parameter: the node runs, its input is the same
    Evaluator(graph).value("keys", "image")
    assert len(KEYS) == 2 and KEYS[0] == KEYS[1] == {"image": ev.port_key("a", "image")}
    graph.disconnect("a", "image")
    graph.connect("two", "cheap", "a", "image")        # the same link again: the same key
    Evaluator(graph).value("keys", "image")
    assert KEYS[2] == KEYS[0]
    graph.connect("b", "image", "keys", "image")       # another input: another key
    Evaluator(graph).value("keys", "image")
    assert KEYS[-1] == {"image": ev.port_key("b", "image")} != KEYS[0]
