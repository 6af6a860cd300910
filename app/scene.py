"""What the app needs to know about a graph's scene, without Qt: which node
is the photo, the camera, the object and the viewer, and the floor geometry
behind placing the object with the mouse (SPEC section 1).

Conventions of the bundled graphs (issue 3): a node with id ``camera`` of
type ``camera`` (params ``fov_y_deg``, ``height_mm``, ``pitch_deg``,
``roll_deg``), a node with id ``object`` of type ``object`` (params ``path``,
``x``, ``y`` in millimetres on the floor, ``yaw`` in degrees, ``scale``,
``albedo``), photos in the ``load_image`` node ``photo`` and the result in
the ``viewer`` node.  A node is recognised by that id (with the parameters
the app edits) or, failing that, as the only node of that type; when there
is none, the features that need it (placement, horizon) are inactive.
"""
from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nodes.graph import Graph

CAMERA_PARAMS = ("fov_y_deg", "height_mm", "pitch_deg", "roll_deg")
OBJECT_PARAMS = ("x", "y")

#: photo files the app opens (by suffix, lower case)
PHOTO_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".hdr")
#: object files (trimesh formats, renderer.objects.SUPPORTED_SUFFIXES)
OBJECT_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
GRAPH_SUFFIXES = (".json",)


def classify_file(path: str | Path) -> str | None:
    """``"photo"``, ``"object"``, ``"graph"`` or None, from the suffix."""
    suffix = Path(path).suffix.lower()
    if suffix in PHOTO_SUFFIXES:
        return "photo"
    if suffix in OBJECT_SUFFIXES:
        return "object"
    if suffix in GRAPH_SUFFIXES:
        return "graph"
    return None


def _find(graph: Graph, node_id: str, type_id: str, params: tuple[str, ...]) -> str | None:
    node = graph.nodes.get(node_id)
    if node is not None and all(p in node.params for p in params):
        return node_id
    of_type = [i for i, n in graph.nodes.items() if n.type == type_id and all(p in n.params for p in params)]
    return of_type[0] if len(of_type) == 1 else None


def object_node(graph: Graph) -> str | None:
    """Id of the object-placement node, or None."""
    return _find(graph, "object", "object", OBJECT_PARAMS)


def camera_node(graph: Graph) -> str | None:
    """Id of the photo-camera node, or None."""
    return _find(graph, "camera", "camera", CAMERA_PARAMS)


def photo_node(graph: Graph) -> str | None:
    """Id of the ``load_image`` node photos go into: ``photo``, else the only one."""
    node = graph.nodes.get("photo")
    if node is not None and node.type == "load_image":
        return "photo"
    loaders = [i for i, n in graph.nodes.items() if n.type == "load_image"]
    return loaders[0] if len(loaders) == 1 else None


def viewer_target(graph: Graph) -> tuple[str, str] | None:
    """The port the viewer shows by default: the ``viewer`` node's image
    (the first viewer node by id when there is no node named ``viewer``)."""
    viewers = sorted(i for i, n in graph.nodes.items() if n.type == "viewer")
    if "viewer" in viewers:
        return ("viewer", "image")
    return (viewers[0], "image") if viewers else None


def photo_camera(graph: Graph):
    """The :class:`renderer.camera.PhotoCamera` of the graph's camera node,
    or None when there is none or its parameters are not a valid camera."""
    node_id = camera_node(graph)
    if node_id is None:
        return None
    from renderer.camera import PhotoCamera
    from renderer.errors import InputError
    try:
        return PhotoCamera(**camera_values(graph, node_id)).validate()
    except (InputError, TypeError, ValueError):
        return None


def camera_values(graph: Graph, node_id: str | None = None) -> dict[str, float] | None:
    """The four values the graph's camera node renders with: its parameters in manual
    mode, the ones its last evaluation took from the photo in auto mode
    (:func:`nodes.library.camera_nodes.values_in_use`); None without a camera node."""
    node_id = node_id or camera_node(graph)
    if node_id is None:
        return None
    from nodes.library.camera_nodes import values_in_use
    return values_in_use(node_id, dict(graph.nodes[node_id].params))


def use_demo_camera(graph: Graph) -> bool:
    """Give the graph's camera node the demo photo's known camera (resources/demo/demo.json),
    in manual mode: the demo photo's camera is known, not to be estimated.  Returns whether
    there was a camera node to set."""
    import json

    from resources import RESOURCES_DIR
    cam = camera_node(graph)
    demo_json = Path(RESOURCES_DIR) / "demo" / "demo.json"
    if cam is None or not demo_json.exists():
        return False
    camera = json.loads(demo_json.read_text()).get("camera", {})
    for name in CAMERA_PARAMS:
        if name in camera:
            graph.set_param(cam, name, float(camera[name]))
    if "mode" in graph.nodes[cam].params:
        graph.set_param(cam, "mode", "manual")
    return True


def floor_point(camera, col: float, row: float, width: int, height: int) -> tuple[float, float] | None:
    """The floor point ``(x, y)`` in millimetres seen at pixel ``(col, row)``
    of a ``width`` × ``height`` image, or None above the horizon."""
    points, valid = camera.pixel_to_floor(np.array([col, row], dtype=np.float64), width, height)
    if not bool(valid):
        return None
    x, y = float(points[0]), float(points[1])
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


def floor_to_pixel(camera, x: float, y: float, width: int, height: int) -> tuple[float, float] | None:
    """Pixel ``(col, row)`` of the floor point ``(x, y, 0)``, or None behind the camera."""
    pixels, depth = camera.world_to_pixel(np.array([x, y, 0.0]), width, height)
    if not float(depth) > 0.0:
        return None
    return float(pixels[0]), float(pixels[1])


def floor_ellipse(camera, x: float, y: float, radius_mm: float, width: int, height: int,
                  segments: int = 48) -> np.ndarray:
    """Pixels ``(segments, 2)`` of a circle of ``radius_mm`` on the floor around
    ``(x, y)`` (NaN where behind the camera): the placement gizmo."""
    t = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    pts = np.stack([x + radius_mm * np.cos(t), y + radius_mm * np.sin(t), np.zeros_like(t)], axis=-1)
    pixels, _ = camera.world_to_pixel(pts, width, height)
    return pixels


def pitch_for_horizon(camera, row: float, width: int, height: int) -> float:
    """The camera pitch (degrees) that puts the horizon at ``row`` of the
    centre column (what dragging the horizon line sets)."""
    return float(camera.with_pitch_from_horizon(row, width, height).pitch_deg)


# ------------------------------------------------------------- several objects (issue 16)
RENDER_TYPE = "prt_render"
OBJECT_TYPE = "object"
REAL_BOX_TYPE = "real_box"
#: how far below the previous object node a new one is drawn in the node editor
NODE_SPACING = 140.0


def render_node(graph: Graph) -> str | None:
    """Id of the PRT Render node the objects feed: ``render``, else the only one."""
    node = graph.nodes.get("render")
    if node is not None and node.type == RENDER_TYPE:
        return "render"
    renders = [i for i, n in graph.nodes.items() if n.type == RENDER_TYPE]
    return renders[0] if len(renders) == 1 else None


#: the node type whose ``yaw_deg`` the viewer's light handle turns
LIGHT_TYPE = "sh_light"


def light_node(graph: Graph) -> str | None:
    """Id of the SH Lighting node whose ``sh`` feeds the render node (the light the
    viewer's handle turns), or None (no render, or its light comes from another node)."""
    render = render_node(graph)
    src = graph.links.get((render, "sh")) if render is not None else None
    if src is None or src[1] != "sh" or graph.nodes[src[0]].type != LIGHT_TYPE:
        return None
    return src[0] if "yaw_deg" in graph.nodes[src[0]].params else None


def _scene_source(graph: Graph, node_id: str) -> str | None:
    """The node whose ``scene`` output feeds ``node_id``'s ``scene`` input."""
    src = graph.links.get((node_id, "scene"))
    return src[0] if src is not None and src[1] == "scene" else None


def object_nodes(graph: Graph) -> list[str]:
    """The graph's object nodes in scene order: the chain of object nodes
    feeding the render node's ``scene`` input (first placed first), or the
    one object node wired to its ``object`` input, or the single object node
    of :func:`object_node`; [] when there is none."""
    render = render_node(graph)
    if render is not None:
        chain = [n for n in _scene_chain(graph, render) if graph.nodes[n].type == OBJECT_TYPE]
        if chain:
            return chain
        src = graph.links.get((render, "object"))
        if src is not None and graph.nodes[src[0]].type == OBJECT_TYPE:
            return [src[0]]
    single = object_node(graph)
    return [single] if single is not None else []


def _scene_chain(graph: Graph, render: str) -> list[str]:
    """The object and Real Box nodes chained into ``render``'s ``scene`` input, in scene order
    (first placed first; real boxes chain through the same ports as objects)."""
    chain: list[str] = []
    node = _scene_source(graph, render)
    while node is not None and node not in chain and graph.nodes[node].type in (OBJECT_TYPE, REAL_BOX_TYPE):
        chain.append(node)
        node = _scene_source(graph, node)
    return chain[::-1]


def selected_object(graph: Graph, selected: str | None) -> str | None:
    """``selected`` when it is one of :func:`object_nodes`, else the last one (or None)."""
    nodes = object_nodes(graph)
    if selected in nodes:
        return selected
    return nodes[-1] if nodes else None


@dataclass
class ChainEdit:
    """An edit of the object chain as engine operations, applied in this
    order (the app makes each an undo command of one macro):
    ``remove`` nodes, ``unlink`` inputs ``(node, port)``, ``add`` nodes
    ``(id, type, params)``, then make ``links`` ``(src, src_port, dst,
    dst_port)`` (replacing what an input had); ``positions`` of the new nodes
    in the node editor; ``select`` is the object to select afterwards."""

    text: str
    remove: list[str] = field(default_factory=list)
    unlink: list[tuple[str, str]] = field(default_factory=list)
    add: list[tuple[str, str, dict]] = field(default_factory=list)
    links: list[tuple[str, str, str, str]] = field(default_factory=list)
    positions: dict[str, list[float]] = field(default_factory=dict)
    select: str | None = None
    #: keyframes of the new nodes, node -> parameter -> [Key, ...] (``Graph.animation``)
    animation: dict[str, dict[str, list]] = field(default_factory=dict)


def new_node_id(graph: Graph, base: str) -> str:
    """A free node id from ``base`` (a file stem, a node id): letters,
    digits, ``_`` and ``-``, not starting with a digit; ``base_2``, ``base_3``
    … when taken."""
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", base).strip("_-") or OBJECT_TYPE
    if not re.match(r"[A-Za-z_]", stem):
        stem = f"{OBJECT_TYPE}_{stem}"
    if stem not in graph.nodes:
        return stem
    root = re.sub(r"_\d+$", "", stem) or stem
    k = 2
    while f"{root}_{k}" in graph.nodes:
        k += 1
    return f"{root}_{k}"


def _position_after(graph: Graph, node_id: str | None) -> dict[str, list[float]] | None:
    positions = graph.ui.get("positions")
    if node_id is None or not isinstance(positions, dict) or node_id not in positions:
        return None
    x, y = positions[node_id]
    return [float(x), float(y) + NODE_SPACING]


def add_object(graph: Graph, params: dict, base: str, text: str | None = None) -> ChainEdit:
    """Add an object node with ``params`` at the end of the scene: linked
    after the last object of the chain into the render node's ``scene``
    input.  A render node fed by ``object`` + ``placement`` becomes a scene
    chain (its object first, then the new one); a render node with no object
    gets the new one on ``scene``; a graph with no render node gets the node
    unlinked."""
    return _append_to_scene(graph, OBJECT_TYPE, params, base, text, "object")


def add_real_box(graph: Graph, params: dict, base: str = "box") -> ChainEdit:
    """Add a Real Box node (a shadow catcher and holdout, :mod:`renderer.real_boxes`) with
    ``params`` at the end of the scene, as :func:`add_object` adds an object."""
    return _append_to_scene(graph, REAL_BOX_TYPE, params, base, None, "real box")


def real_boxes(graph: Graph) -> list:
    """The :class:`renderer.real_boxes.RealBox` of every Real Box node in the render's scene chain,
    from their parameters (for the viewer's outlines; none is evaluated)."""
    from renderer.real_boxes import RealBox
    render = render_node(graph)
    chain = _scene_chain(graph, render) if render is not None else []
    return [RealBox.from_params(n, graph.nodes[n].params) for n in chain if graph.nodes[n].type == REAL_BOX_TYPE]


def _append_to_scene(graph: Graph, type_id: str, params: dict, base: str, text: str | None,
                     label: str) -> ChainEdit:
    new = new_node_id(graph, base)
    edit = ChainEdit(text or f"Add {label} {new}", add=[(new, type_id, dict(params))], select=new)
    render = render_node(graph)
    chain = object_nodes(graph)
    last = chain[-1] if chain else None
    if render is not None:
        if (render, "scene") in graph.links and last is not None:
            # after whatever feeds the render: the last object, or a real box after it
            tail = _scene_source(graph, render) or last
            edit.links += [(tail, "scene", new, "scene"), (new, "scene", render, "scene")]
        elif (render, "object") in graph.links and last is not None and graph.nodes[last].type == OBJECT_TYPE:
            edit.unlink += [(render, p) for p in ("object", "placement") if (render, p) in graph.links]
            edit.links += [(last, "scene", new, "scene"), (new, "scene", render, "scene")]
        elif (render, "object") not in graph.links and (render, "placement") not in graph.links:
            edit.links.append((new, "scene", render, "scene"))
    pos = _position_after(graph, last)
    if pos is not None:
        edit.positions[new] = pos
    return edit


def duplicate_object(graph: Graph, node_id: str, changes: dict | None = None) -> ChainEdit:
    """A copy of object node ``node_id`` (its parameters updated by
    ``changes``, e.g. a new position) added at the end of the scene.

    The copy gets the original's keyframes too.  A changed numeric parameter
    that is animated has its keys moved by the change (``changes[p] −
    params[p]``, the values at the current frame), so a copy set beside the
    original follows the same path beside it rather than snapping back onto
    it at the keys."""
    from nodes.animation import Key
    old = graph.nodes[node_id].params
    params = copy.deepcopy(old)
    params.update(changes or {})
    edit = add_object(graph, params, node_id, f"Duplicate object {node_id}")
    keys = graph.animation.get(node_id, {})
    if keys:
        new = edit.add[0][0]
        moved = {}
        for name, ks in keys.items():
            shift = 0.0
            if name in (changes or {}) and isinstance(old.get(name), (int, float)):
                shift = float(params[name]) - float(old[name])
            moved[name] = [Key(k.frame, k.value + shift, k.interp) if shift else k for k in ks]
        edit.animation[new] = moved
    return edit


def delete_object(graph: Graph, node_id: str) -> ChainEdit:
    """Remove object node ``node_id``; what its ``scene`` output fed takes
    the scene before it instead (the chain stays linked), or loses its scene
    input when it was the first.  The object before it is selected next (the
    one after it when it was the first)."""
    chain = object_nodes(graph)
    before = _scene_source(graph, node_id)
    edit = ChainEdit(f"Delete object {node_id}", remove=[node_id])
    if before is not None:
        for (dst, dport), (src, sport) in sorted(graph.links.items()):
            if src == node_id and sport == "scene":
                edit.links.append((before, "scene", dst, dport))
    rest = [n for n in chain if n != node_id]
    if rest:
        k = chain.index(node_id) if node_id in chain else len(rest)
        edit.select = rest[max(0, k - 1)]
    return edit


def placed_objects(graph: Graph, prepared=None) -> list:
    """The :class:`renderer.multi_object.PlacedObject` of each object node of
    :func:`object_nodes` whose file and parameters make one (scene order;
    the others are left out): what picking and contact work on.

    ``prepared(node_id)`` gives a node's prepared object, or None to leave
    the node out (the app passes what the last evaluation gave, so the GUI
    thread never loads a mesh or runs a PRT precomputation); by default it is
    the object node's memoised one
    (:func:`nodes.library.object_nodes.prepared_object`, loaded when it is not
    memoised yet)."""
    from nodes.library.object_nodes import prepared_object
    from nodes.paths import resolve_path
    from renderer.multi_object import PlacedObject
    from renderer.placement import Placement
    out = []
    for node_id in object_nodes(graph):
        node = graph.nodes[node_id]
        if node.type != OBJECT_TYPE:
            continue
        p = node.params
        try:
            if not p["path"]:
                continue
            if prepared is not None:
                obj = prepared(node_id)
                if obj is None:
                    continue
            else:
                albedo = p["albedo"] if p["colour"] == "constant" else None
                obj = prepared_object(resolve_path(p["path"], graph.base_dir or ""), p["size_mm"],
                                      p["face_budget"], albedo, *([p["units"]] if "units" in p else []))
            placement = Placement(p["x"], p["y"], p["yaw"], p["scale"], p.get("z", 0.0)).validate()
        except Exception:  # noqa: BLE001 - a node the render would refuse is not pickable either
            continue
        out.append(PlacedObject(node_id, obj, placement))
    return out
