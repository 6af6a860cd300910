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

import math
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
    params = graph.nodes[node_id].params
    try:
        return PhotoCamera(**{k: float(params[k]) for k in CAMERA_PARAMS}).validate()
    except (InputError, TypeError, ValueError):
        return None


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
