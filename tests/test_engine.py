"""Engine semantics: caching, invalidation, overrides, bypass, type and cycle
refusal, failure isolation, events.  Uses small arithmetic node types
registered here, whose results are known independently."""
import numpy as np
import pytest

from nodes.errors import GraphError, NodeError, PortValueError
from nodes.evaluate import Evaluator
from nodes.graph import Graph, Override
from nodes.registry import register, get_schema
from nodes.schema import NodeSchema, Param, Port
from nodes.types import PortType

CALLS: list[str] = []


def _source(ctx, inputs, params):
    CALLS.append(ctx.node_id)
    return {"image": np.full((4, 5, 3), params["value"], np.float32)}


def _scale(ctx, inputs, params):
    CALLS.append(ctx.node_id)
    if params["factor"] == 13.0:
        raise PortValueError("image", "thirteen is unlucky")
    if params["factor"] == 17.0:
        raise ZeroDivisionError("a bug")
    return {"image": inputs["image"] * np.float32(params["factor"])}


def _add(ctx, inputs, params):
    CALLS.append(ctx.node_id)
    b = inputs["b"] if inputs["b"] is not None else 0
    return {"image": (inputs["a"] + b).astype(np.float32), "mask": inputs["a"][..., :1].copy()}


def _sh(ctx, inputs, params):
    CALLS.append(ctx.node_id)
    return {"sh": np.arange(9, dtype=np.float64)}




def _refine(ctx, inputs, params):
    CALLS.append(ctx.node_id)
    assert inputs["raw"] is None, "a bypass-only input was evaluated for a running node"
    return {"image": -inputs["image"]}


def _register_once():
    try:
        get_schema("t_source")
        return
    except GraphError:
        pass
    register(NodeSchema("t_source", "Source", "Test", "constant image", _source,
                        outputs=(Port("image", PortType.IMAGE, ""),),
                        params=(Param("value", "float", 1.0, "value", -10, 10),)))
    register(NodeSchema("t_scale", "Scale", "Test", "multiply", _scale, version=2,
                        inputs=(Port("image", PortType.IMAGE, ""),),
                        outputs=(Port("image", PortType.IMAGE, ""),),
                        params=(Param("factor", "float", 2.0, "factor", -100, 100),),
                        bypass={"image": "image"},
                        migrate=lambda v, p: {"factor": p.pop("gain", 2.0)} if v == 1 else p,
                        legacy_ids=("t_multiply",)))
    register(NodeSchema("t_add", "Add", "Test", "sum", _add,
                        inputs=(Port("a", PortType.IMAGE, ""), Port("b", PortType.IMAGE, "", optional=True)),
                        outputs=(Port("image", PortType.IMAGE, ""), Port("mask", PortType.MASK, ""))))
    register(NodeSchema("t_sh", "SH", "Test", "sh", _sh, outputs=(Port("sh", PortType.SH, ""),)))
    register(NodeSchema("t_refine", "Refine", "Test", "negate, or pass 'raw' when bypassed", _refine,
                        inputs=(Port("image", PortType.IMAGE, ""),
                                Port("raw", PortType.IMAGE, "", optional=True, bypass_only=True)),
                        outputs=(Port("image", PortType.IMAGE, ""),),
                        bypass={"image": "raw"}))


_register_once()


@pytest.fixture
def chain():
    """src(1) → a(×2) → add ← b(×3) ← src; add = 2 + 3 = 5 per pixel."""
    g = Graph()
    g.add_node("t_source", "src", {"value": 1.0})
    g.add_node("t_scale", "a", {"factor": 2.0})
    g.add_node("t_scale", "b", {"factor": 3.0})
    g.add_node("t_add", "add")
    g.connect("src", "image", "a", "image")
    g.connect("src", "image", "b", "image")
    g.connect("a", "image", "add", "a")
    g.connect("b", "image", "add", "b")
    CALLS.clear()
    return g


def test_values_and_topological_order(chain):
    ev = Evaluator(chain)
    out = ev.value("add", "image")
    assert out.shape == (4, 5, 3) and np.allclose(out, 5.0)
    order = chain.topological_order()
    assert order.index("src") < order.index("a") < order.index("add")
    assert sorted(CALLS) == ["a", "add", "b", "src"]


def test_second_evaluation_is_all_cache(chain):
    ev = Evaluator(chain)
    ev.value("add", "image")
    CALLS.clear()
    ev.value("add", "image")
    assert CALLS == []
    assert all(r.cached for r in ev.last_report.runs.values())


def test_parameter_change_reruns_only_downstream(chain):
    ev = Evaluator(chain)
    ev.value("add", "image")
    CALLS.clear()
    chain.set_param("b", "factor", 4.0)
    out = ev.value("add", "image")
    assert np.allclose(out, 6.0)
    assert sorted(CALLS) == ["add", "b"]
    assert sorted(ev.last_report.executed()) == ["add", "b"]
    assert ev.last_report.runs["src"].cached and ev.last_report.runs["a"].cached


def test_changing_back_hits_the_cache(chain):
    ev = Evaluator(chain)
    ev.value("add", "image")
    chain.set_param("b", "factor", 4.0)
    ev.value("add", "image")
    CALLS.clear()
    chain.set_param("b", "factor", 3.0)
    assert np.allclose(ev.value("add", "image"), 5.0)
    assert CALLS == []


def test_keys_depend_on_ancestors_not_siblings(chain):
    ev = Evaluator(chain)
    ka, kb = ev.node_key("a"), ev.node_key("b")
    chain.set_param("b", "factor", 7.0)
    assert ev.node_key("a") == ka and ev.node_key("b") != kb
    chain.set_param("src", "value", 2.0)
    assert ev.node_key("a") != ka


def test_constant_override_replaces_port_and_skips_upstream(chain):
    ev = Evaluator(chain)
    chain.set_override("a", "image", Override("constant", value=[10.0]))
    out = ev.value("add", "image")
    assert np.allclose(out, 10.0 + 3.0)
    assert "a" not in CALLS
    chain.set_override("a", "image", None)
    assert np.allclose(ev.value("add", "image"), 5.0)


def test_file_override_and_its_fingerprint(chain, tmp_path):
    from renderer.image_io import write_image
    path = tmp_path / "layer.exr"
    write_image(path, np.full((4, 5, 3), 0.25, np.float32))
    chain.set_override("b", "image", Override("file", path=str(path)))
    ev = Evaluator(chain)
    assert np.allclose(ev.value("add", "image"), 2.25)
    write_image(path, np.full((4, 5, 3), 0.75, np.float32))   # new content → new key
    assert np.allclose(ev.value("add", "image"), 2.75)


def test_bypass_passes_the_declared_input(chain):
    ev = Evaluator(chain)
    chain.set_bypass("a", True)
    assert np.allclose(ev.value("add", "image"), 1.0 + 3.0)
    with pytest.raises(GraphError, match="cannot be bypassed"):
        chain.set_bypass("add", True)


def test_bypass_only_inputs_are_evaluated_only_while_bypassed(chain):
    # src → a(×2) → refine ← b(×3) [raw]: running, refine never pulls b;
    # bypassed, it pulls only b (not a).
    chain.add_node("t_refine", "refine")
    chain.connect("a", "image", "refine", "image")
    chain.connect("b", "image", "refine", "raw")
    ev = Evaluator(chain)
    CALLS.clear()
    assert np.allclose(ev.value("refine", "image"), -2.0)
    assert sorted(CALLS) == ["a", "refine", "src"]
    chain.set_bypass("refine", True)
    CALLS.clear()
    assert np.allclose(ev.value("refine", "image"), 3.0)
    assert CALLS == ["b"]


def test_a_bypass_only_input_must_be_an_optional_bypass_source():
    with pytest.raises(ValueError, match="bypass_only"):
        register(NodeSchema("t_bad_refine", "Bad", "Test", "", _refine,
                            inputs=(Port("raw", PortType.IMAGE, "", bypass_only=True),),
                            outputs=(Port("image", PortType.IMAGE, ""),)))


def test_type_mismatch_and_unknown_ports_are_refused(chain):
    chain.add_node("t_sh", "sh")
    with pytest.raises(GraphError, match="type mismatch"):
        chain.connect("sh", "sh", "add", "b")
    with pytest.raises(GraphError, match="no output 'nope'"):
        chain.connect("src", "nope", "add", "b")
    with pytest.raises(GraphError, match="no input 'c'"):
        chain.connect("src", "image", "add", "c")
    assert chain.links[("add", "b")] == ("b", "image")   # the old link is untouched


def test_cycles_are_refused(chain):
    with pytest.raises(GraphError, match="cycle"):
        chain.connect("add", "image", "a", "image")
    with pytest.raises(GraphError, match="cycle"):
        chain.connect("a", "image", "a", "image")
    assert chain.links[("a", "image")] == ("src", "image")


def test_unconnected_required_input_names_node_and_port():
    g = Graph()
    g.add_node("t_scale", "lonely")
    with pytest.raises(NodeError) as info:
        Evaluator(g).value("lonely", "image")
    assert info.value.node_id == "lonely" and info.value.port == "image"
    assert "lonely" in str(info.value) and "t_scale" in str(info.value)


def test_failure_names_node_and_keeps_other_caches(chain):
    ev = Evaluator(chain)
    ev.value("add", "image")
    chain.set_param("b", "factor", 13.0)
    CALLS.clear()
    with pytest.raises(NodeError) as info:
        ev.value("add", "image")
    err = info.value
    assert (err.node_id, err.node_type, err.port) == ("b", "t_scale", "image")
    assert "thirteen" in str(err)
    assert ev.last_report.runs["b"].error
    # the rest is intact: 'a' is still cached, and fixing b recovers
    CALLS.clear()
    assert np.allclose(ev.value("a", "image"), 2.0) and CALLS == []
    chain.set_param("b", "factor", 3.0)
    assert np.allclose(ev.value("add", "image"), 5.0)


def test_internal_error_becomes_a_node_error(chain):
    chain.set_param("b", "factor", 17.0)
    with pytest.raises(NodeError, match="internal error: ZeroDivisionError"):
        Evaluator(chain).value("add", "image")


def test_parameters_are_checked():
    g = Graph()
    g.add_node("t_scale", "s")
    with pytest.raises(GraphError, match="above the maximum"):
        g.set_param("s", "factor", 1000)
    with pytest.raises(GraphError, match="expected a number"):
        g.set_param("s", "factor", "two")
    with pytest.raises(GraphError, match="no parameter 'gain'"):
        g.set_param("s", "gain", 1)
    assert g.nodes["s"].params["factor"] == 2.0


def test_events_reach_listeners_and_a_broken_listener_is_isolated(chain):
    seen = []
    chain.events.subscribe(lambda e: 1 / 0)
    unsubscribe = chain.events.subscribe(seen.append)
    chain.set_param("a", "factor", 5.0)
    chain.disconnect("add", "b")
    chain.set_override("b", "image", Override("constant", value=[1.0]))
    Evaluator(chain).value("add", "image")
    kinds = [e.kind for e in seen]
    assert kinds[:3] == ["param_changed", "link_removed", "override_changed"]
    assert "output_changed" in kinds
    assert chain.events.listener_errors and isinstance(chain.events.listener_errors[0], ZeroDivisionError)
    unsubscribe()
    chain.set_param("a", "factor", 6.0)
    assert kinds == [e.kind for e in seen]


def test_remove_node_removes_its_links(chain):
    chain.remove_node("b")
    assert ("add", "b") not in chain.links and "b" not in chain.nodes
    assert np.allclose(Evaluator(chain).value("add", "image"), 2.0)


def test_the_links_index_of_an_evaluation_is_the_graphs_inputs():
    """nodes.evaluate.links_by_node (an evaluation reads links from it, not by scanning them
    for every node): every bundled graph's nodes get what Graph.inputs_of gives."""
    from pathlib import Path

    from nodes.evaluate import links_by_node
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    graphs = sorted((Path(RESOURCES_DIR) / "graphs").glob("*.json"))
    assert graphs
    for path in graphs:
        graph = load_graph(path)
        index = links_by_node(graph)
        assert sum(len(v) for v in index.values()) == len(graph.links) > 0
        for node_id in graph.nodes:
            assert index.get(node_id, {}) == graph.inputs_of(node_id), (path.name, node_id)


def test_a_file_fingerprint_follows_its_kind(tmp_path):
    """nodes.fingerprint.file_fingerprint with one stat: a file's content, a folder's files, a
    missing path and something that is neither (a fifo) each get their own kind of key."""
    import os

    from nodes.fingerprint import file_fingerprint
    f = tmp_path / "a.bin"
    f.write_bytes(b"one")
    first = file_fingerprint(str(f))
    f.write_bytes(b"two!")
    assert file_fingerprint(str(f)) != first and len(first) == 64
    folder = tmp_path / "faces"
    folder.mkdir()
    (folder / "px.png").write_bytes(b"x")
    assert file_fingerprint(str(folder)).startswith("folder:")
    assert file_fingerprint(str(tmp_path / "none")).startswith("missing:")
    os.mkfifo(tmp_path / "pipe")
    assert file_fingerprint(str(tmp_path / "pipe")).startswith("not-a-file:")
