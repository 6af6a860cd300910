"""Graphs that cannot break the loader (issue 20 item 2): mutants of the
bundled graphs load (and their camera and lighting nodes evaluate or fail with
the project's error) or are refused with the project's error, never anything
else; and the named cases of the issue, one by one."""
from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nodes.errors import GraphError, GraphFileError
from nodes.graph_file import MAX_GRAPH_BYTES, MAX_GRAPH_DEPTH, json_depth, load_graph, loads_graph

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import fuzz_graphs  # noqa: E402

DOCS = fuzz_graphs.bundled_documents()
BASE = str(fuzz_graphs.GRAPHS_DIR)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(DOCS)), rng=st.randoms(use_true_random=False))
def test_mutants_load_or_are_refused_with_our_error(name, rng):
    text = fuzz_graphs.render(fuzz_graphs.mutate(DOCS[name], rng), rng)
    outcome = fuzz_graphs.check_one(text, BASE)        # anything but a NeucompError propagates
    assert outcome in ("refused", "loaded, evaluated", "loaded, evaluation refused", "loaded, nothing to evaluate")


def _raw(mutate) -> str:
    doc = copy.deepcopy(DOCS["raw.json"])
    mutate(doc)
    return json.dumps(doc)


def _refused(text: str) -> GraphError:
    with pytest.raises(GraphError) as info:
        loads_graph(text, source="g.json", base_dir=BASE)
    assert "g.json" in str(info.value)
    assert len(str(info.value)) < 400
    return info.value


@pytest.mark.parametrize("node, param, value", [
    ("render", "net_short_side", float("nan")), ("render", "net_short_side", float("inf")),
    ("render", "net_short_side", 10 ** 400), ("render", "net_short_side", 2 ** 63), ("render", "net_short_side", 1.5),
    ("light", "yaw_deg", float("nan")), ("light", "yaw_deg", float("-inf")), ("light", "yaw_deg", 10 ** 400),
    ("light", "coefficients", [float("nan")] * 9), ("light", "coefficients", [10 ** 400] * 9),
    ("light", "coefficients", [0.0] * 10_000), ("camera", "fov_y_deg", 1e308 * 10), ("photo", "path", "x" * 10_000),
    ("photo", "path", "a\u0000b"),
])
def test_bad_numbers_name_the_parameter(node, param, value):
    exc = _refused(_raw(lambda d: d["nodes"][node]["params"].__setitem__(param, value)))
    assert exc.field == f"nodes.{node}.params.{param}"


def test_integers_of_more_than_4300_digits_and_deep_nesting():
    exc = _refused('{"schema": 1, "nodes": {}, "x": ' + "1" * 5000 + "}")
    assert "4300" in str(exc)
    for depth in (MAX_GRAPH_DEPTH + 1, 5000, 200_000):
        exc = _refused('{"schema": 1, "nodes": {}, "ui": {"x": ' + "[" * depth + "]" * depth + "}}")
        assert "nested" in str(exc)
    assert json_depth('{"a": "[[[[", "b": [[1]]}') == 3
    assert json_depth('"\\"[[["') == 0


def test_size_bound(tmp_path):
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(MAX_GRAPH_BYTES + 1)
    with pytest.raises(GraphFileError, match="MB"):
        load_graph(big)
    with pytest.raises(GraphFileError, match="MB"):
        loads_graph(" " * (MAX_GRAPH_BYTES + 1))


@pytest.mark.parametrize("value", [[float("nan")], [float("inf")] * 3, [1.0] * 28, [10 ** 400], ["a"], [], [[1]]])
def test_constant_overrides(value):
    exc = _refused(_raw(lambda d: d["nodes"]["blend"].__setitem__(
        "overrides", {"composite": {"kind": "constant", "value": value}})))
    assert exc.field == "nodes.blend.overrides.composite"


@pytest.mark.parametrize("positions", [{"photo": [float("nan"), 0]}, {"photo": [0]}, {"photo": "a"},
                                       {"photo": [10 ** 400, 0]}, {"photo": [True, 0]}, [1, 2], {"photo": [1e300, 0]}])
def test_ui_positions(positions):
    exc = _refused(_raw(lambda d: d.__setitem__("ui", {"positions": positions})))
    assert exc.field.startswith("ui.positions")


def test_good_positions_and_schema_0_links_into_bad_inputs():
    graph = loads_graph(_raw(lambda d: d.__setitem__("ui", {"positions": {"photo": [1.5, -2]}})), base_dir=BASE)
    assert graph.ui["positions"]["photo"] == [1.5, -2]
    doc = {"schema": 0, "nodes": {"photo": {"type": "load_image", "inputs": []}},
           "links": [["photo", "image", "photo", "x"]]}
    assert _refused(json.dumps(doc)).field == "nodes.photo.inputs"
