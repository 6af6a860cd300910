"""The engine in a process of its own (nodes.engine_process): a real child process, the
default graph, its values against this process's own evaluation of the same graph."""
from __future__ import annotations

import operator
import os
import signal

import numpy as np
import pytest

from nodes.engine_process import EngineProcess, enabled
from nodes.evaluate import evaluate_targets
from nodes.frame_cache import FrameCache
from nodes.graph_file import load_graph
from renderer.layer_support import known_photo_box, known_support
from resources import RESOURCES_DIR

pytestmark = [pytest.mark.gl, pytest.mark.skipif(not enabled(), reason="the engine process is POSIX only")]

COMPOSITE = ("blend", "composite")


@pytest.fixture(scope="module")
def engine():
    e = EngineProcess()
    e.start()
    assert e.wait_ready(60), e.failures
    yield e
    e.close()


def _graph(dx: float = 0.0):
    g = load_graph(RESOURCES_DIR / "graphs" / "default.json")
    g.set_param("object", "x", g.node("object").params["x"] + dx)
    return g


def test_a_primed_child_gives_this_process_s_frames_bit_for_bit_with_their_photo_box(engine):
    from app.display import FrameEncoder, to_rgb8
    engine.prime(_graph(), [COMPOSITE], 2)
    assert engine.wait_ready(300), engine.failures
    encoder = FrameEncoder()
    for k, dx in enumerate((40.0, 80.0)):
        graph = _graph(dx)
        out = engine.evaluate(graph.copy(), [COMPOSITE], proxy=2)
        assert out is not None and out.error is None, out
        assert out.proxy == 2
        # the photo and what depends on it alone came from the prime: cache hits there
        assert out.report.runs["photo"].cached and out.report.runs["light"].cached
        assert not out.report.runs["render"].cached
        remote = out.values[COMPOSITE]
        here, _, proxy = evaluate_targets(graph.copy(), FrameCache(), [COMPOSITE], 2)
        assert proxy == 2 and remote.shape == (360, 640, 3) and remote.dtype == np.float32
        assert np.array_equal(remote, here[COMPOSITE])
        # the composite's photo box came across: outside it the frame is its photo
        mark = known_photo_box(remote)
        assert mark is not None
        y0, y1, x0, x1 = mark[1]
        assert 0 < y1 - y0 < 360 and 0 < x1 - x0 < 640
        # ... so the viewer's encoder converts the second frame only where it changed, and
        # gives the whole frame's own picture
        picture = encoder.encode(remote)
        assert np.array_equal(picture, to_rgb8(remote)), k
    assert engine.frames >= 2


def test_a_top_level_layer_keeps_its_support_box(engine):
    graph = _graph()
    target = ("shadow", "shadow")
    out = engine.evaluate(graph.copy(), [target], proxy=2)
    assert out is not None and out.error is None
    here, _, _ = evaluate_targets(graph.copy(), FrameCache(), [target], 2)
    assert np.array_equal(out.values[target], here[target])
    assert known_support(out.values[target]) == known_support(here[target]) is not None


def test_an_error_comes_back_named_and_the_child_stays(engine, tmp_path):
    graph = _graph()
    graph.set_param("photo", "path", str(tmp_path / "missing.png"))
    out = engine.evaluate(graph, [COMPOSITE], proxy=2)
    assert out is not None and out.values == {}
    assert "photo" in out.failed and "missing.png" in out.error
    assert engine.ready()           # still there for the next frame


def test_a_failed_evaluation_leaves_its_report_with_the_caller(tmp_path):
    from nodes.errors import NodeError
    graph = _graph()
    graph.set_param("photo", "path", str(tmp_path / "missing.png"))
    made = []
    with pytest.raises(NodeError):
        evaluate_targets(graph, FrameCache(), [COMPOSITE], 2, made)
    assert made and made[-1].last_report.runs["photo"].error is not None


def test_a_request_the_child_cannot_read_is_an_error_and_the_child_is_given_up():
    e = EngineProcess()
    e.start()
    assert e.wait_ready(60)
    graph = _graph()
    graph.nodes["photo"].params["unpicklable"] = _Unreadable()
    out = e.evaluate(graph, [COMPOSITE], proxy=2)
    assert out is not None and "could not read" in out.error
    assert not e.alive and e.evaluate(_graph(), [COMPOSITE], proxy=2) is None
    assert e._proc.poll() is not None          # stopped, not left running
    e.close()


class _Unreadable:
    """Pickles here; unpickling it raises (KeyError), as a value of a plugin the child lacks would."""

    def __reduce__(self):
        return (operator.getitem, ({}, "not there"))


def test_a_graph_that_cannot_be_pickled_is_left_to_the_caller(engine):
    graph = _graph()
    graph.nodes["photo"].params["unpicklable"] = lambda: None
    assert engine.evaluate(graph, [COMPOSITE], proxy=2) is None
    assert engine.alive and engine.ready()


def test_a_dead_child_is_given_up_and_answers_none():
    e = EngineProcess()
    e.start()
    assert e.wait_ready(60)
    os.kill(e.pid, signal.SIGKILL)
    assert e.evaluate(_graph(), [COMPOSITE], proxy=2) is None
    assert not e.alive and e.failures
    assert e.evaluate(_graph(), [COMPOSITE], proxy=2) is None     # never again
    e.close()


def test_off_by_the_environment(monkeypatch):
    monkeypatch.setenv("NEUCOMP_ENGINE_PROCESS", "0")
    assert not enabled()
