"""Object units (issue 16 item 4): the unit of OBJ, PLY and STL files chosen
or inferred, glTF in metres, implausible sizes scaled with a note, version-1
graphs keeping their objects' size, and the PRT precomputation's progress
and cancellation (renderer.prt, renderer.prt_cache, nodes.events,
the object node, neucomp run's notes).

The truth each test compares with is computed here, independently of
renderer.objects: box sizes written into the files, trimesh's own reading of
the file, and sizes worked out by hand."""
from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
import trimesh

from nodes.errors import NodeError
from nodes.evaluate import Evaluator
from nodes.events import NodeProgress, progress_events
from nodes.graph import Graph
from nodes.graph_file import load_graph
from renderer import prt_cache
from renderer.cancel import Cancelled
from renderer.errors import InputError
from renderer.objects import infer_units, load_object
from resources import RESOURCES_DIR

PRT_FAST = {"vertex_samples": 32, "floor_samples": 128, "grid_size": 24}
MM_PER = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4}


def _box_file(path, extents) -> None:
    trimesh.creation.box(extents=extents).export(path)


def _extent(mesh) -> np.ndarray:
    return np.ptp(mesh.vertices.astype(np.float64), axis=0)


# ------------------------------------------------------------ the rule ----

@pytest.mark.parametrize("extent,unit", [
    (0.004, "m"), (1.0, "m"), (2.99, "m"), (3.01, "cm"), (20.0, "cm"), (94.0, "cm"),
    (95.0, "mm"), (200.0, "mm"), (2000.0, "mm"), (50000.0, "mm")])
def test_inferred_unit_is_the_metric_one_nearest_300_mm_as_a_ratio(extent, unit):
    # worked out by hand: |log(e f / 300)| is smallest for mm when e >= 300/sqrt(10) = 94.87,
    # for cm when 300/sqrt(1000) ... i.e. 3 <= e < 94.87, for m below 3
    assert infer_units(extent) == unit
    ratios = {u: abs(math.log(extent * MM_PER[u] / 300.0)) for u in ("mm", "cm", "m")}
    assert ratios[unit] == min(ratios.values())


# ------------------------------------------------------- files and units ----

@pytest.mark.parametrize("suffix", ["obj", "ply", "stl"])
@pytest.mark.parametrize("unit", ["mm", "cm", "m", "inch"])
def test_a_cube_of_known_size_in_each_unit_has_the_same_size(tmp_path, suffix, unit):
    size_mm = np.array([250.0, 160.0, 90.0])
    path = tmp_path / f"box_{unit}.{suffix}"
    _box_file(path, size_mm / MM_PER[unit])
    mesh = load_object(path, units=unit)
    assert np.allclose(_extent(mesh), size_mm, rtol=1e-5)
    assert mesh.units == unit and not mesh.rescaled and mesh.warnings == []
    assert mesh.vertices[:, 2].min() == 0.0


@pytest.mark.parametrize("unit", ["mm", "cm", "m"])
def test_auto_finds_the_metric_unit_of_a_tabletop_object(tmp_path, unit):
    size_mm = np.array([250.0, 160.0, 90.0])
    path = tmp_path / f"box_{unit}.obj"
    _box_file(path, size_mm / MM_PER[unit])
    mesh = load_object(path, units="auto")
    assert np.allclose(_extent(mesh), size_mm, rtol=1e-5)
    assert mesh.units == unit
    # a unit other than mm is said, with how to change it
    notes = [w for w in mesh.warnings if "units inferred" in w]
    assert (notes == []) == (unit == "mm")
    if notes:
        assert f"as {unit}" in notes[0] and "set units" in notes[0]


def test_auto_never_infers_inches(tmp_path):
    path = tmp_path / "box_inch.obj"
    _box_file(path, (10.0, 5.0, 3.0))        # a 10-inch box
    assert load_object(path, units="auto").units == "cm"
    assert np.isclose(_extent(load_object(path, units="inch")).max(), 254.0)


def test_a_glb_is_metres_and_y_up(tmp_path):
    path = tmp_path / "box.glb"
    # glTF frame: x 0.3 m, y (up) 0.5 m, z (towards the viewer) 0.2 m
    _box_file(path, (0.3, 0.5, 0.2))
    for units in ("auto", "m"):
        mesh = load_object(path, units=units)
        assert np.allclose(_extent(mesh), (300.0, 200.0, 500.0), rtol=1e-5)   # +Y up -> +Z up
        assert mesh.units == "m" and mesh.warnings == []
    # a mesh-format unit does not apply to glTF: metres still, and the note says so
    mesh = load_object(path, units="cm")
    assert np.allclose(_extent(mesh), (300.0, 200.0, 500.0), rtol=1e-5)
    assert any("glTF/GLB files are in metres" in w for w in mesh.warnings)


def test_default_keeps_the_file_numbers_as_millimetres(tmp_path):
    # callers that name no unit get what load_object always did
    path = tmp_path / "unit.obj"
    _box_file(path, (1.0, 1.0, 1.0))
    mesh = load_object(path)
    assert np.allclose(_extent(mesh), 1.0) and not mesh.rescaled
    with pytest.raises(InputError, match="units must be one of"):
        load_object(path, units="feet")


# ----------------------------------------------------- implausible sizes ----

@pytest.mark.parametrize("name,extents,why", [
    ("tiny.obj", (0.004, 0.002, 0.001), "under 10 mm"),        # 4 mm read in metres
    ("huge.ply", (60000.0, 30000.0, 9000.0), "over 20 m"),     # 60 m read in mm
    ("huge.glb", (40.0, 10.0, 5.0), "over 20 m")])             # 40 m glTF
def test_implausible_sizes_are_scaled_to_300_mm_with_a_note(tmp_path, name, extents, why):
    path = tmp_path / name
    _box_file(path, extents)
    mesh = load_object(path, units="auto")
    e = _extent(mesh)
    assert np.isclose(e.max(), 300.0, rtol=1e-6)
    # the shape is kept: the extents keep their ratios
    source = np.sort(np.asarray(extents, float))
    assert np.allclose(np.sort(e) / e.max(), source / source.max(), rtol=1e-5)
    assert mesh.rescaled
    note = next(w for w in mesh.warnings if "implausible" in w)
    assert why in note and "scaled to 300 mm" in note and "set units" in note and "size_mm" in note
    assert name in note


def test_a_named_unit_keeps_an_implausible_size_and_names_the_cause(tmp_path):
    path = tmp_path / "unit.obj"
    _box_file(path, (1.0, 1.0, 1.0))
    mesh = load_object(path, units="mm")
    assert np.allclose(_extent(mesh), 1.0) and not mesh.rescaled
    note = next(w for w in mesh.warnings if "under 10 mm" in w)
    assert "auto" in note and "size_mm" in note
    # size_mm is an explicit size: no unit, no note
    sized = load_object(path, units="mm", size_mm=1.0)
    assert np.allclose(_extent(sized), 1.0) and sized.warnings == []
    # and the undo the rescaling note offers, units = the file's unit, gives the file's size back
    tiny = tmp_path / "tiny.obj"
    _box_file(tiny, (0.004, 0.004, 0.004))
    assert load_object(tiny, units="auto").rescaled
    assert np.allclose(_extent(load_object(tiny, units="m")), 4.0, rtol=1e-5)


# ------------------------------------------------------------ migration ----

def _v1_graph(tmp_path, path: str, scale: float = 2.5) -> Graph:
    doc = {"schema": 1, "app_version": "0.1.0", "nodes": {"object": {
        "type": "object", "version": 1, "inputs": {},
        "params": {"path": path, "x": 0.0, "y": -1500.0, "yaw": 30.0, "scale": scale, "size_mm": 0.0,
                   "colour": "file", "albedo": [0.8, 0.8, 0.8], "face_budget": 20000}}}}
    f = tmp_path / "old.json"
    f.write_text(json.dumps(doc))
    return load_graph(f)


@pytest.mark.slow
def test_version_1_graphs_keep_their_objects_size(tmp_path):
    # the bundled teapot at scale 2.5, evaluated through the node (its PRT is cached by content)
    g = _v1_graph(tmp_path, "$RESOURCES/objects/teapot.ply")
    assert g.nodes["object"].params["units"] == "mm"
    ev = Evaluator(g)
    out = ev.evaluate(["object"])["object"]
    # the old code took the PLY's numbers as millimetres: trimesh's own reading of the file
    raw = trimesh.load(RESOURCES_DIR / "objects" / "teapot.ply", process=False)
    old = np.ptp(np.asarray(raw.vertices), axis=0)
    assert np.allclose(_extent(out["object"].mesh), old, rtol=1e-6)
    assert out["placement"].scale == 2.5
    assert not any("units" in n or "implausible" in n for n in ev.last_report.runs["object"].notes)


@pytest.mark.parametrize("name,extents,factor", [("unit.obj", (1.0, 1.0, 1.0), 1.0),
                                                 ("box.glb", (0.3, 0.5, 0.2), 1000.0)])
def test_version_1_meaning_of_units_for_other_files(tmp_path, name, extents, factor):
    path = tmp_path / name
    _box_file(path, extents)
    g = _v1_graph(tmp_path, str(path))
    units = g.nodes["object"].params["units"]
    assert units == ("m" if name.endswith(".glb") else "mm")
    mesh = load_object(path, units=units)
    raw = trimesh.load(path, force="mesh", process=False)
    old = np.sort(np.ptp(np.asarray(raw.vertices), axis=0) * factor)
    assert np.allclose(np.sort(_extent(mesh)), old, rtol=1e-6)
    assert not mesh.rescaled


def test_bundled_graphs_objects_are_version_2_auto_and_keep_their_size():
    for f in sorted((RESOURCES_DIR / "graphs").glob("*.json")):
        doc = json.loads(f.read_text())
        for node_id, n in doc["nodes"].items():
            if n["type"] != "object":
                continue
            assert n["version"] == 2 and n["params"]["units"] == "auto", (f.name, node_id)
            path = n["params"]["path"].replace("$RESOURCES", str(RESOURCES_DIR))
            raw = trimesh.load(path, process=False)
            mesh = load_object(path, units="auto")
            assert mesh.units == "mm" and mesh.warnings in ([], [w for w in mesh.warnings if "open" in w])
            assert np.allclose(_extent(mesh), np.ptp(np.asarray(raw.vertices), axis=0), rtol=1e-6)


# ------------------------------------------------- progress, cancel, cache ----

def _mesh():
    m = trimesh.creation.icosphere(subdivisions=2, radius=40.0)
    v = np.asarray(m.vertices, np.float32)
    v[:, 2] -= v[:, 2].min()
    return v, np.asarray(m.faces, np.int32)


def test_progress_is_monotone_and_reaches_one(tmp_path):
    v, f = _mesh()
    seen = []
    data = prt_cache.precompute(v, f, cache_dir=tmp_path, progress=lambda x, s: seen.append((x, s)), **PRT_FAST)
    fractions = [x for x, _ in seen]
    assert len(seen) > 5 and fractions[0] == 0.0 and fractions[-1] == 1.0 and seen[-1][1] == "done"
    assert all(a <= b for a, b in zip(fractions, fractions[1:]))
    assert all(0.0 <= x <= 1.0 for x in fractions)
    assert {"floor shadow, coarse grid", "vertex transfer and floor bounce"} <= {s for _, s in seen}
    # a cache hit does no work and reports none
    again = []
    hit = prt_cache.precompute(v, f, cache_dir=tmp_path, progress=lambda x, s: again.append(x), **PRT_FAST)
    assert hit.from_cache and again == []
    assert np.array_equal(hit.transfer, data.transfer)


@pytest.mark.parametrize("at_call", [1, 4])
def test_cancel_leaves_no_cache_file_and_the_next_run_computes_fully(tmp_path, at_call):
    v, f = _mesh()
    calls = []

    def cancel_at(x, stage):
        calls.append(x)
        if len(calls) == at_call:
            raise Cancelled("PRT precomputation cancelled")

    with pytest.raises(Cancelled):
        prt_cache.precompute(v, f, cache_dir=tmp_path, progress=cancel_at, **PRT_FAST)
    assert len(calls) == at_call
    assert list(tmp_path.iterdir()) == []              # no cache entry, no temporary left
    stats = {}
    data = prt_cache.precompute(v, f, cache_dir=tmp_path, stats=stats, **PRT_FAST)
    assert stats["cache_hit"] is False and len(list(tmp_path.glob("*.npz"))) == 1
    # the full result, as an uncached run gives it
    ref = prt_cache.precompute(v, f, use_cache=False, **PRT_FAST)
    assert np.array_equal(data.transfer, ref.transfer) and np.array_equal(data.bounce, ref.bounce)
    assert np.array_equal(data.shadow.coeffs, ref.shadow.coeffs)


def test_node_progress_events_and_cancel():
    from nodes.events import EventEmitter
    bus = EventEmitter()
    got = []
    bus.subscribe(got.append)
    p = NodeProgress("obj", "PRT precomputation of x.obj", bus)
    p(0.0, "start")
    p(0.25, "coarse")
    p(0.2, "coarse")            # never goes back
    assert [e.detail["fraction"] for e in got] == [0.0, 0.25, 0.25]
    assert all(e.kind == "node_progress" and e.node_id == "obj" for e in got)
    got[-1].detail["cancel"]()
    with pytest.raises(Cancelled, match="PRT precomputation of x.obj cancelled at 25 %"):
        p(0.3, "coarse")
    p.close()
    assert got[-1].detail["done"] and got[-1].detail["cancelled"]
    # work that never reported sends no done event
    quiet = NodeProgress("obj", "nothing", bus)
    quiet.close()
    assert got[-1].detail["what"] != "nothing"


@pytest.mark.slow
def test_units_that_give_the_same_mesh_hit_the_prt_cache(tmp_path, monkeypatch):
    # a box in centimetres: auto infers cm, and naming cm gives the same object-frame mesh
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "box_cm.obj"
    _box_file(path, (25.0, 16.0, 9.0))
    a, b = load_object(path, units="auto"), load_object(path, units="cm")
    assert np.array_equal(a.vertices, b.vertices)
    assert prt_cache.cache_key(a.vertices, a.faces, None, {}) == prt_cache.cache_key(b.vertices, b.faces, None, {})
    # through the node: units auto, then cm, then another scale: one precomputation, reported once
    g = Graph(str(tmp_path))
    g.add_node("object", "object", {"path": str(path), "units": "auto"})
    reports = []
    off = progress_events.subscribe(lambda e: reports.append(e) if e.node_id == "object" else None)
    try:
        ev = Evaluator(g)
        first = ev.evaluate(["object"])["object"]["object"]
        assert any("units inferred as cm" in n for n in ev.last_report.runs["object"].notes)
        n_first = len(reports)
        g.set_param("object", "units", "cm")
        second = ev.evaluate(["object"])["object"]["object"]
        g.set_param("object", "scale", 1.7)
        ev.evaluate(["object"])
    finally:
        off()
    assert n_first > 2 and reports[n_first - 1].detail["done"]
    assert len(reports) == n_first                       # the later runs did no precomputation
    assert second.prt.from_cache and np.array_equal(first.prt.transfer, second.prt.transfer)
    assert len(list((tmp_path / "cache" / "prt").glob("*.npz"))) == 1


@pytest.mark.slow
def test_cancelling_the_object_node_stops_the_evaluation_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "ring.obj"
    _box_file(path, (0.5, 0.2, 0.1))      # metres
    g = Graph(str(tmp_path))
    g.add_node("object", "object", {"path": str(path)})

    def cancel_first(event):
        if event.node_id == "object" and not event.detail["done"]:
            event.detail["cancel"]()

    off = progress_events.subscribe(cancel_first)
    try:
        with pytest.raises(NodeError) as err:
            Evaluator(g).evaluate(["object"])
    finally:
        off()
    message = str(err.value)
    assert "PRT precomputation of ring.obj cancelled" in message and "\n" not in message
    assert not list((tmp_path / "cache").rglob("*.npz"))
    # the next evaluation computes it: the cancelled run memoised nothing
    ev = Evaluator(g)
    obj = ev.evaluate(["object"])["object"]["object"]
    assert not obj.prt.from_cache and len(list((tmp_path / "cache").rglob("*.npz"))) == 1
    assert np.allclose(_extent(obj.mesh), (500.0, 200.0, 100.0), rtol=1e-6)      # metres inferred


@pytest.mark.slow
def test_neucomp_run_prints_the_object_notes(tmp_path, monkeypatch, capsys):
    from app.cli_run import _NodeMessages
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "huge.obj"
    _box_file(path, (60000.0, 30000.0, 9000.0))
    g = Graph(str(tmp_path))
    g.add_node("object", "object", {"path": str(path)})
    ev = Evaluator(g)
    messages = _NodeMessages(g, ev, quiet=False)
    try:
        ev.evaluate(["object"])
        g.set_param("object", "x", 10.0)        # runs again: the note is not repeated
        ev.evaluate(["object"])
    finally:
        messages.close()
    err = capsys.readouterr().err
    notes = [line for line in io.StringIO(err).read().splitlines() if line.startswith("note: object:")]
    assert len(notes) == 1 and "scaled to 300 mm" in notes[0] and "huge.obj" in notes[0]
    assert "PRT precomputation of huge.obj" in err         # the progress bar's label
