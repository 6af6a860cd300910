"""Graph files: round trip, migration, refusal with a named field, atomic
save, and a property-based fuzz of the loader."""
import copy
import json
import os

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import tests.test_engine  # noqa: F401  (registers the test node types)
from nodes.errors import GraphFileError
from nodes.animation import Key
from nodes.graph import Graph, Override
from nodes.graph_file import (SCHEMA_VERSION, dumps_graph, graph_to_dict, load_graph, loads_graph, save_graph)
from resources import RESOURCES_DIR


def _sample_graph() -> Graph:
    g = Graph()
    g.add_node("t_source", "src", {"value": 0.5})
    g.add_node("t_scale", "s", {"factor": 3.0})
    g.add_node("t_add", "sum")
    g.connect("src", "image", "s", "image")
    g.connect("s", "image", "sum", "a")
    g.connect("src", "image", "sum", "b")
    g.set_bypass("s", True)
    g.set_override("sum", "mask", Override("constant", value=[0.25]))
    g.ui["positions"] = {"src": [0, 0], "s": [200, 0]}
    return g


def test_round_trip_is_identical():
    g = _sample_graph()
    text = dumps_graph(g)
    g2 = loads_graph(text)
    assert dumps_graph(g2) == text
    assert g2.links == g.links and g2.nodes["s"].bypass and g2.nodes["sum"].overrides["mask"].value == [0.25]
    assert json.loads(text)["schema"] == SCHEMA_VERSION


def test_bundled_graphs_load():
    for path in (RESOURCES_DIR / "graphs").glob("*.json"):
        g = load_graph(path)
        assert g.output_nodes(), path


def test_schema_0_is_migrated():
    legacy = {"schema": 0, "nodes": {"src": {"type": "t_source", "params": {"value": 2.0}},
                                     "s": {"type": "t_scale", "params": {"factor": 4.0}}},
              "links": [["src", "image", "s", "image"]]}
    g = loads_graph(json.dumps(legacy))
    assert g.links == {("s", "image"): ("src", "image")}
    assert g.nodes["s"].version == 2  # node migrated from version 1 as well


def test_node_version_migration_and_legacy_type_id():
    doc = {"schema": 1, "nodes": {"m": {"type": "t_multiply", "version": 1, "params": {"gain": 5.0}}}}
    g = loads_graph(json.dumps(doc))
    assert g.nodes["m"].type == "t_scale" and g.nodes["m"].params["factor"] == 5.0 and g.nodes["m"].version == 2


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.update(schema=99), "schema"),
    (lambda d: d["nodes"]["src"].update(type="no_such_node"), "nodes.src.type"),
    (lambda d: d["nodes"]["s"].update(version=7), "nodes.s.version"),
    (lambda d: d["nodes"]["src"]["params"].update(value=99.0), "nodes.src.params.value"),
    (lambda d: d["nodes"]["src"]["params"].update(value="x"), "nodes.src.params.value"),
    (lambda d: d["nodes"]["src"]["params"].update(extra=1), "nodes.src.params.extra"),
    (lambda d: d["nodes"]["s"]["inputs"].update(image=["ghost", "image"]), "nodes.s.inputs.image"),
    (lambda d: d["nodes"]["s"]["inputs"].update(image="src"), "nodes.s.inputs.image"),
    (lambda d: d["nodes"]["sum"]["inputs"].update(a=["src", "mask"]), "nodes.sum.inputs.a"),
    (lambda d: d.update(schema=0, nodes=None), "nodes"),      # found by the fuzz test below
])
def test_bad_documents_name_the_field(mutate, field):
    doc = graph_to_dict(_sample_graph())
    mutate(doc)
    with pytest.raises(GraphFileError) as info:
        loads_graph(json.dumps(doc), source="g.json")
    assert info.value.field == field and "g.json" in str(info.value)


def test_cycle_in_file_is_refused():
    doc = graph_to_dict(_sample_graph())
    doc["nodes"]["src"]["inputs"] = {}
    doc["nodes"]["s"]["inputs"] = {"image": ["sum", "image"]}
    doc["nodes"]["sum"]["inputs"] = {"a": ["s", "image"]}
    with pytest.raises(GraphFileError, match="cycle"):
        loads_graph(json.dumps(doc))


@pytest.mark.parametrize("content, message", [
    (b"", "empty"), (b"  \n", "only white space"), (b"{not json", "not valid JSON"), (b"[1, 2]", "not a graph"),
    (b'{"hello": 1}', "not a graph"), (b"\xff\xfe\x00", "not UTF-8"),
])
def test_files_that_are_not_graphs(tmp_path, content, message):
    p = tmp_path / "bad.json"
    p.write_bytes(content)
    with pytest.raises(GraphFileError, match=message) as info:
        load_graph(p)
    assert str(p) in str(info.value)


def test_missing_path_and_folder(tmp_path):
    with pytest.raises(GraphFileError, match="nope.json does not exist"):
        load_graph(tmp_path / "nope.json")
    with pytest.raises(GraphFileError, match="is a folder"):
        load_graph(tmp_path)


def test_save_is_atomic_and_a_failed_save_keeps_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "g.json"
    g = _sample_graph()
    save_graph(g, p)
    before = p.read_bytes()
    g.set_param("src", "value", 0.75)

    def boom(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(GraphFileError, match="No space left"):
        save_graph(g, p)
    monkeypatch.undo()
    assert p.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["g.json"]   # no temporary left behind
    save_graph(g, p)
    assert load_graph(p).nodes["src"].params["value"] == 0.75


# ---- property-based fuzz -------------------------------------------------------
_BASE = graph_to_dict(_sample_graph())
_json_leaf = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True),
                       st.text(max_size=8), st.sampled_from(["src", "s", "sum", "image", "mask", "a", "b",
                                                             "t_source", "t_scale", "t_add", "constant", "file"]))
_json = st.recursive(_json_leaf, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                        st.dictionaries(st.text(max_size=6), kids, max_size=4)),
                     max_leaves=12)


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


_ALL_PATHS = list(_paths(_BASE))


@st.composite
def mutated_graphs(draw):
    doc = copy.deepcopy(_BASE)
    for _ in range(draw(st.integers(1, 4))):
        path = draw(st.sampled_from(_ALL_PATHS))
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        parent, key = None, None
        target = doc
        try:
            for k in path:
                if not isinstance(target, (dict, list)):   # an earlier mutation put a leaf here
                    raise TypeError
                parent, key, target = target, k, target[k]
        except (KeyError, IndexError, TypeError):
            continue
        if parent is None:
            if action == "replace":
                doc = draw(_json)
            continue
        if action == "replace":
            parent[key] = draw(_json)
        elif action == "delete":
            del parent[key]
        elif isinstance(target, dict):
            target[draw(st.text(max_size=6))] = draw(_json)
        elif isinstance(target, list):
            target.append(draw(_json))
    return doc


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_graphs())
@pytest.mark.slow
def test_fuzzed_graphs_load_or_raise_our_error(doc):
    try:
        text = json.dumps(doc)
    except (ValueError, TypeError):
        return
    try:
        g = loads_graph(text)
    except GraphFileError:
        return
    # whatever loaded must be internally consistent and survive a round trip
    for (dst, port), (src, sport) in g.links.items():
        assert src in g.nodes and dst in g.nodes
        assert g.check_link(src, sport, dst, port) is None
    assert dumps_graph(loads_graph(dumps_graph(g))) == dumps_graph(g)


@settings(max_examples=30, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) | st.text(max_size=4),
                    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=3), kids, max_size=3),
                    max_leaves=12))
def test_a_graph_s_copy_is_its_equal_and_shares_nothing_it_could_write(nested):
    """Graph.copy (what the app hands the worker every frame): the same graph file, and writing
    into the copy's nested params, UI state, keys or overrides leaves the original as it was."""
    g = load_graph(RESOURCES_DIR / "graphs" / "several_objects.json")
    node = next(iter(g.nodes))
    g.ui["nested"] = {"v": copy.deepcopy(nested), "l": [nested]}
    g.animation[node] = {"x": [Key(0.0, [1.0, 2.0]), Key(4.0, [3.0, 4.0], "linear")]}
    g.nodes[node].overrides["out"] = Override("constant", value=[0.5, 0.25])
    before = dumps_graph(g)
    h = g.copy()
    assert dumps_graph(h) == before and h.ui == g.ui
    h.ui["nested"]["l"].append(1)
    h.ui["nested"]["v"] = None
    h.animation[node]["x"][0].value[1] = 9.0
    h.animation[node]["x"].pop()
    h.nodes[node].overrides["out"].value.append(1.0)
    h.nodes[node].params.clear()
    assert dumps_graph(g) == before and g.ui["nested"] == {"v": nested, "l": [nested]}
