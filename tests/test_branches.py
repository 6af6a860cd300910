"""Independent branches of a graph run side by side (nodes/branches.py).

Concurrency is shown without timing: two branch nodes meet at a
``threading.Barrier`` of two parties, which only a side-by-side run passes
(one after the other, the first would wait for a partner that never comes).
"""
import threading

import numpy as np
import pytest

from nodes import branches
from nodes.errors import GraphError, NodeError
from nodes.evaluate import Evaluator
from nodes.graph import Graph
from nodes.registry import get_schema, register
from nodes.schema import NodeSchema, Param, Port
from nodes.types import PortType

RUNS: list[tuple[str, int, int | None]] = []     # (node id, thread ident, ctx.threads)
BARRIER: dict[str, threading.Barrier] = {}
LOCK = threading.Lock()


def _record(ctx):
    with LOCK:
        RUNS.append((ctx.node_id, threading.get_ident(), ctx.threads))


def _source(ctx, inputs, params):
    _record(ctx)
    return {"image": np.full((2, 3, 3), params["value"], np.float32)}


def _meet(ctx, inputs, params):
    _record(ctx)
    if params["barrier"]:
        BARRIER[params["barrier"]].wait(timeout=10)
    if params["fail"]:
        raise ValueError("meant to fail")
    return {"image": inputs["image"] * np.float32(params["factor"])}


def _join(ctx, inputs, params):
    _record(ctx)
    return {"image": inputs["a"] + inputs["b"]}


def _register_once():
    try:
        get_schema("tb_source")
        return
    except GraphError:
        pass
    image = (Port("image", PortType.IMAGE, ""),)
    register(NodeSchema("tb_source", "Source", "Test", "constant", _source, outputs=image,
                        params=(Param("value", "float", 1.0, "value", -10, 10),)))
    register(NodeSchema("tb_bound", "Bound source", "Test", "constant, thread-bound", _source, outputs=image,
                        params=(Param("value", "float", 1.0, "value", -10, 10),), thread_bound=True))
    register(NodeSchema("tb_meet", "Meet", "Test", "scale, after meeting the other branch", _meet,
                        inputs=image, outputs=image,
                        params=(Param("factor", "float", 2.0, "factor", -10, 10),
                                Param("barrier", "str", "", "barrier name"),
                                Param("fail", "bool", False, "raise"))))
    register(NodeSchema("tb_bound_meet", "Bound meet", "Test", "scale, thread-bound", _meet,
                        inputs=image, outputs=image, thread_bound=True,
                        params=(Param("factor", "float", 2.0, "factor", -10, 10),
                                Param("barrier", "str", "", "barrier name"),
                                Param("fail", "bool", False, "raise"))))
    register(NodeSchema("tb_join", "Join", "Test", "a + b", _join,
                        inputs=(Port("a", PortType.IMAGE, ""), Port("b", PortType.IMAGE, "")), outputs=image))


_register_once()


def _diamond(source_type="tb_source", barrier="meet", fail_b=False):
    """src → a (×2), b (×3) → join: 5 × value."""
    g = Graph()
    g.add_node(source_type, "src", {"value": 1.0})
    g.add_node("tb_meet", "a", {"factor": 2.0, "barrier": barrier})
    g.add_node("tb_meet", "b", {"factor": 3.0, "barrier": barrier, "fail": fail_b})
    g.add_node("tb_join", "join")
    for n in ("a", "b"):
        g.connect("src", "image", n, "image")
    g.connect("a", "image", "join", "a")
    g.connect("b", "image", "join", "b")
    BARRIER[barrier] = threading.Barrier(2)
    RUNS.clear()
    return g


def _runs(node):
    return [r for r in RUNS if r[0] == node]


def test_branches_run_side_by_side_and_share_the_threads():
    ev = Evaluator(_diamond(), threads=2)
    assert np.allclose(ev.value("join", "image"), 5.0)
    assert {r[2] for r in _runs("a") + _runs("b")} == {1}         # one thread each
    assert _runs("join")[0][2] == 2 and _runs("src")[0][2] == 2   # the whole budget alone


def test_shared_upstream_node_runs_once():
    ev = Evaluator(_diamond(), threads=2)
    ev.value("join", "image")
    assert len(_runs("src")) == 1 and len(_runs("a")) == 1 and len(_runs("b")) == 1


def test_thread_bound_node_runs_on_the_evaluating_thread():
    ev = Evaluator(_diamond("tb_bound"), threads=2)
    assert np.allclose(ev.value("join", "image"), 5.0)
    assert _runs("src")[0][1] == threading.get_ident()
    assert len({r[1] for r in _runs("a") + _runs("b")}) == 2       # still side by side


def test_not_parallel_runs_everything_in_turn_on_this_thread():
    g = _diamond(barrier="")
    ev = Evaluator(g, threads=2, parallel=False)
    assert np.allclose(ev.value("join", "image"), 5.0)
    assert {r[1] for r in RUNS} == {threading.get_ident()}
    assert {r[2] for r in RUNS} == {2}


def test_failing_branch_names_its_node_and_leaves_nothing_running():
    g = _diamond(fail_b=True)
    ev = Evaluator(g, threads=2)
    with pytest.raises(NodeError) as err:
        ev.value("join", "image")
    assert "'b'" in str(err.value) and "meant to fail" in str(err.value)
    assert len(_runs("a")) == 1 and ev.last_report.runs["b"].error
    g.set_param("b", "fail", False)
    g.set_param("b", "barrier", "")
    RUNS.clear()
    assert np.allclose(ev.value("join", "image"), 5.0)
    assert [r[0] for r in RUNS] == ["b", "join"]                   # a came from the cache


def test_nested_branches_finish_with_a_busy_pool():
    """join4 ← (join_l ← a, b), (join_r ← c, d): more branches than pool threads."""
    g = Graph()
    g.add_node("tb_source", "src", {"value": 1.0})
    for n, f in zip("abcd", (1.0, 2.0, 3.0, 4.0)):
        g.add_node("tb_meet", n, {"factor": f})
        g.connect("src", "image", n, "image")
    for j, (x, y) in (("jl", "ab"), ("jr", "cd")):
        g.add_node("tb_join", j)
        g.connect(x, "image", j, "a")
        g.connect(y, "image", j, "b")
    g.add_node("tb_join", "top")
    g.connect("jl", "image", "top", "a")
    g.connect("jr", "image", "top", "b")
    RUNS.clear()
    result = {}
    worker = threading.Thread(target=lambda: result.update(v=Evaluator(g, threads=2).value("top", "image")))
    worker.start()
    worker.join(timeout=30)
    assert not worker.is_alive(), "nested branch evaluation deadlocked"
    assert np.allclose(result["v"], 10.0)
    assert sorted(r[0] for r in RUNS) == sorted(["src", "a", "b", "c", "d", "jl", "jr", "top"])


@pytest.mark.gl
def test_the_network_branches_of_the_default_graph_run_side_by_side_with_the_same_result():
    """Shadow and reflection nets in parallel (1-thread onnxruntime sessions)
    give the composite of an evaluation that runs them in turn (2 threads)."""
    from pathlib import Path

    from nets.inference import load_model
    from nodes.graph_file import load_graph
    from nodes.paths import resolve_path
    from resources import RESOURCES_DIR
    graph = load_graph(Path(RESOURCES_DIR) / "graphs" / "default.json")
    graph.set_bypass("shadow", False)
    target = [("blend", "composite")]
    one_by_one, side_by_side = Evaluator(graph, threads=2, parallel=False), Evaluator(graph, threads=2)
    for x in (0.0, 40.0):             # the second frame: only the object moved, both nets re-run
        graph.set_param("object", "x", x)
        a = one_by_one.evaluate(target)[target[0]]
        b = side_by_side.evaluate(target)[target[0]]
        assert np.abs(a - b).max() < 1e-5
    assert sorted(side_by_side.last_report.executed()) == ["blend", "object", "reflection", "render", "shadow"]
    for node in ("shadow", "reflection"):
        model = load_model(resolve_path(graph.node(node).params["model"], graph.base_dir), node)
        # on the box around its support (extent 'support', nets.region_run) or the whole grid
        assert 1 in model.narrow or 1 in model.boxed, f"the {node} net did not run on one thread"


def test_cheap_branches_run_in_turn_on_this_thread(monkeypatch):
    """Once a and b are known to take well under CHEAP_BRANCH_MS, a change that
    re-runs both runs them one after the other with all the threads."""
    # Any recorded run counts as cheap here: what is checked is the scheduling, not this machine's clock.
    monkeypatch.setattr(branches, "CHEAP_BRANCH_MS", float("inf"))
    g = _diamond(barrier="")
    first = Evaluator(g, threads=2)
    first.value("join", "image")
    ev = Evaluator(g, cache=first.cache, threads=2)      # a new evaluator on the same cache, as the app makes
    assert ev.recent_run_ms("a") is not None and ev.recent_run_ms("b") is not None
    RUNS.clear()
    g.set_param("src", "value", 2.0)
    assert np.allclose(ev.value("join", "image"), 10.0)
    assert {r[1] for r in RUNS} == {threading.get_ident()} and {r[2] for r in RUNS} == {2}


def test_a_thread_bound_node_evicted_during_the_evaluation_is_not_run_again():
    """The planner saw the thread-bound source cached; the cache then drops it
    before the branches read it: they get the planned outputs (no run on a
    branch thread, where its OpenGL context would not be current)."""
    from nodes.evaluate import OutputCache

    class Forgetful(OutputCache):
        forget: str | None = None

        def get(self, key):
            hit = super().get(key)
            if key == self.forget and hit is not None:
                self.forget = None
                return hit                       # the planner's look-up, then it is gone
            return None if key == getattr(self, "gone", None) else hit

    g = _diamond("tb_bound")
    cache = Forgetful()
    ev = Evaluator(g, cache=cache, threads=2)
    ev.value("join", "image")
    g.set_param("a", "factor", 4.0)
    g.set_param("b", "factor", 5.0)
    BARRIER["meet"] = threading.Barrier(2)
    for n in ("a", "b"):                         # both heavy, whatever the first run measured
        cache.run_ms[(n, "tb_meet", False)] = 100.0
    key = ev.node_key("src")
    cache.forget = cache.gone = key
    RUNS.clear()
    assert np.allclose(ev.value("join", "image"), 9.0)
    assert not _runs("src")


def _behind_a_bound_node(fail_b=False):
    """s1 (1) → a → t (thread-bound) → join.a; s2 (2) → b → join.b: 1·2·3 + 2·5 = 16.

    Without a look ahead, join runs t first (thread-bound), a inside it, and
    only then b: a and b never overlap, and their barrier breaks."""
    g = Graph()
    g.add_node("tb_source", "s1", {"value": 1.0})
    g.add_node("tb_source", "s2", {"value": 2.0})
    g.add_node("tb_meet", "a", {"factor": 2.0, "barrier": "ahead"})
    g.add_node("tb_meet", "b", {"factor": 5.0, "barrier": "ahead", "fail": fail_b})
    g.add_node("tb_bound_meet", "t", {"factor": 3.0})
    g.add_node("tb_join", "join")
    g.connect("s1", "image", "a", "image")
    g.connect("s2", "image", "b", "image")
    g.connect("a", "image", "t", "image")
    g.connect("t", "image", "join", "a")
    g.connect("b", "image", "join", "b")
    BARRIER["ahead"] = threading.Barrier(2)
    RUNS.clear()
    return g


def test_chains_that_feed_a_thread_bound_node_start_side_by_side_with_the_others():
    """The default graph's camera and light estimates beside the roughness net and the
    object (nodes.branches.BranchRunner.prefetch): a and b meet at a barrier."""
    g = _behind_a_bound_node()
    ev = Evaluator(g, threads=2)
    assert np.allclose(ev.value("join", "image"), 16.0)
    assert len({r[1] for r in _runs("a") + _runs("b")}) == 2
    assert _runs("t")[0][1] == threading.get_ident()
    assert sorted(r[0] for r in RUNS) == ["a", "b", "join", "s1", "s2", "t"]     # each once
    for n in ("a", "b"):
        g.set_param(n, "barrier", "")
    serial = Evaluator(g, threads=2, parallel=False)
    assert np.array_equal(serial.value("join", "image"), ev.value("join", "image"))


def test_an_error_in_a_chain_started_ahead_is_its_node_s_error():
    g = _behind_a_bound_node(fail_b=True)
    g.set_param("a", "barrier", "")
    g.set_param("b", "barrier", "")
    ev = Evaluator(g, threads=2)
    with pytest.raises(NodeError) as err:
        ev.value("join", "image")
    assert "'b'" in str(err.value) and "meant to fail" in str(err.value)
    assert ev.last_report.runs["b"].error and len(_runs("b")) == 1


def test_an_evaluator_and_its_frames_outputs_are_freed_without_the_cycle_collector():
    """The app makes an evaluator a frame: once dropped, it and every output it held go at
    once (no reference cycle waiting for ``gc``), so the next frame can take their memory
    (renderer.frame_buffers)."""
    import gc
    import weakref
    g = _diamond()
    gc.collect()
    gc.disable()
    try:
        ev = Evaluator(g, threads=2)
        out = ev.value("join", "image")
        assert np.allclose(out, 5.0)
        gone_ev = weakref.ref(ev)
        held = [weakref.ref(ev.last_values[n]["image"]) for n in ("src", "a", "b")]
        del ev
        assert gone_ev() is None
        import time
        deadline = time.monotonic() + 5.0         # a branch thread may still be unwinding its last frame
        while any(r() is not None for r in held) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert all(r() is None for r in held)     # the cache of that evaluator went with it
    finally:
        gc.enable()
