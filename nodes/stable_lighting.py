"""Stable lighting over a shot in batch replay (``neucomp run ... --stable-lighting``).

Before the frames are rendered, every SH Lighting node in mode ``estimate``
(without an override of its own) is evaluated on every frame of the shot,
with what it reads (the photo and the camera); the estimates are smoothed by
:func:`nets.light_temporal.stabilise` (the camera's pan between frames
measured from the images, a Gaussian over frames in the shot's common world
frame) and each frame is then rendered with its smoothed lighting, given to
the node's ``sh`` and ``sh_rgb`` outputs as constant overrides (so the
exported header and its graph record the lighting that was rendered).

The lighting of the shot is written to ``DIR/.neucomp_lighting.json`` (per
frame and node: the estimate, the stabilised lighting and the measured pan);
a rerun with the same digest reads it instead of estimating again, so a
resumed run renders its remaining frames with the lighting the first run
would have given them.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from renderer.errors import NeucompError

from .graph import Graph, Override

LIGHTING_RECORD = ".neucomp_lighting.json"


def estimate_nodes(graph: Graph) -> list[str]:
    """The SH Lighting nodes in mode ``estimate`` whose outputs are not overridden."""
    return sorted(i for i, n in graph.nodes.items()
                  if n.type == "sh_light" and n.params.get("mode") == "estimate"
                  and not ({"sh", "sh_rgb"} & set(n.overrides)))


def shot_lighting(graph: Graph, evaluator, items: Sequence, keys: Sequence[str], set_input: Callable,
                  sigma: float, folder: Path, digest: str, progress: Callable | None = None,
                  pans: dict[str, float] | None = None) -> dict:
    """The stabilised lighting of every frame: ``{key: {node: (sh (9,), sh_rgb (9, 3))}}``.

    Parameters
    ----------
    graph, evaluator
        The batch's graph and evaluator.
    items : sequence
        The frames in shot order (paths or :class:`nodes.sequence.VideoFrame`).
    keys : sequence of str
        Each frame's key (its output stem).
    set_input : callable
        ``set_input(item)`` points the input node at the frame.
    sigma : float
        Smoothing width in frames (:func:`nets.light_temporal.stabilise`).
    folder : Path
        The output folder (the lighting record goes there).
    digest : str
        The run's digest: the record is reused only under the same one.
    progress : callable, optional
        Wraps the frame list (a progress bar).
    pans : dict, optional
        The camera's yaw per frame key (degrees about +Z, positive left: an
        imported camera's, :func:`nodes.animation.chan_keys`); without it the
        pan is measured from the frames.

    Returns
    -------
    dict
        Frames whose estimate failed are left out (their render reports the error).
    """
    from nets.light_temporal import PanTracker, stabilise, thumbnail
    from renderer.atomic import atomic_write_text
    nodes = estimate_nodes(graph)
    if not nodes:
        return {}
    record_path = Path(folder) / LIGHTING_RECORD
    try:
        old = json.loads(record_path.read_text())
    except (OSError, ValueError):
        old = None
    if isinstance(old, dict) and old.get("digest") == digest and old.get("sigma") == sigma \
            and [f.get("frame") for f in old.get("frames", [])] == list(keys):
        return _from_record(old, nodes)
    raw: dict[str, dict[str, list]] = {n: {"sh": [], "rgb": [], "pan": [], "keys": []} for n in nodes}
    trackers = {n: PanTracker() for n in nodes}
    iterator = progress(list(zip(items, keys))) if progress else zip(items, keys)
    for item, key in iterator:
        try:
            set_input(item)
            targets = []
            for n in nodes:
                links = graph.inputs_of(n)
                targets += [(n, "sh"), (n, "sh_rgb"), links["background"], links["camera"]]
            values = evaluator.evaluate(targets)
        except (NeucompError, KeyError, MemoryError):
            continue
        for n in nodes:
            links = graph.inputs_of(n)
            cam = values[links["camera"]]
            thumb = thumbnail(values[links["background"]])
            r = raw[n]
            if pans is not None and key in pans:
                r["pan"].append(float(pans[key]))
            else:
                r["pan"].append(trackers[n].add(thumb, fov_y_deg=cam.fov_y_deg, pitch_deg=cam.pitch_deg))
            r["sh"].append(np.asarray(values[(n, "sh")], np.float64))
            r["rgb"].append(np.asarray(values[(n, "sh_rgb")], np.float64).reshape(9, 3))
            r["keys"].append(key)
    out: dict = {}
    frames_doc: dict[str, dict] = {k: {"frame": k} for k in keys}
    for n in nodes:
        r = raw[n]
        if not r["keys"]:
            continue
        stable, stable_rgb = stabilise(r["sh"], r["rgb"], r["pan"], sigma)
        for i, key in enumerate(r["keys"]):
            out.setdefault(key, {})[n] = (stable[i], stable_rgb[i])
            frames_doc[key][n] = {"estimate": r["sh"][i].tolist(), "estimate_rgb": r["rgb"][i].reshape(-1).tolist(),
                                  "stable": stable[i].tolist(), "stable_rgb": stable_rgb[i].reshape(-1).tolist(),
                                  "pan_deg": r["pan"][i]}
    atomic_write_text(record_path, json.dumps({"digest": digest, "sigma": sigma, "nodes": nodes,
                                               "frames": [frames_doc[k] for k in keys]}))
    return out


def _from_record(doc: dict, nodes: list[str]) -> dict:
    out: dict = {}
    for frame in doc.get("frames", []):
        for n in nodes:
            if n in frame:
                out.setdefault(frame["frame"], {})[n] = (np.asarray(frame[n]["stable"], np.float64),
                                                         np.asarray(frame[n]["stable_rgb"], np.float64).reshape(9, 3))
    return out


def apply(graph: Graph, nodes: Sequence[str], lighting: dict | None) -> None:
    """Give a frame's stabilised lighting to the outputs of ``nodes`` (:func:`estimate_nodes`
    of the graph before the run) as constant overrides; a node the frame has no
    lighting for (or ``lighting`` None: the run is over) loses them again."""
    for n in nodes:
        value = (lighting or {}).get(n)
        if value is None:
            graph.set_override(n, "sh", None)
            graph.set_override(n, "sh_rgb", None)
            continue
        sh, rgb = value
        graph.set_override(n, "sh", Override("constant", value=[float(v) for v in sh]))
        graph.set_override(n, "sh_rgb", Override("constant", value=[float(v) for v in np.asarray(rgb).reshape(-1)]))
