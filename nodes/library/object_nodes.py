"""The object node: a virtual object on the floor, alone or one of several
(issue 16): object nodes chain through their ``scene`` ports, each adding
itself to the objects before it, and the PRT Render node draws the scene."""
from __future__ import annotations

from pathlib import Path

from renderer.bounded_memo import BoundedMemo
from renderer.errors import InputError

from ..events import NodeProgress
from ..fingerprint import file_fingerprint
from ..registry import register
from ..schema import NodeSchema, Param, Port
from ..types import PortType

# Prepared objects (mesh + PRT) by content: moving an object re-runs this node
# with new x/y, and must not reload the file or its precomputation.
_PREPARED = BoundedMemo(8)


def prepared_object(path: str, size_mm: float, face_budget: int, albedo: list[float] | None,
                    units: str = "mm", progress=None):
    """Load an object file and its PRT precomputation, memoised by file content
    and settings (the PRT itself is also cached on disk by mesh content).

    ``units`` as :func:`renderer.objects.load_object`'s; ``progress(fraction,
    stage)`` is called during a PRT precomputation (not on a cache hit) and
    may raise to cancel it (:class:`renderer.cancel.Cancelled`): nothing is
    memoised or cached then."""
    from renderer.objects import load_object
    from renderer.realtime import prepare_object
    key = (path, file_fingerprint(path), size_mm, face_budget, None if albedo is None else tuple(albedo), units)
    hit = _PREPARED.get(key)
    if hit is not None:
        return hit
    mesh = load_object(path, size_mm=size_mm or None, albedo=albedo, face_budget=face_budget, units=units)
    obj = prepare_object(mesh, progress=progress)
    _PREPARED.put(key, obj)
    return obj


def _object(ctx, inputs, params):
    from renderer.multi_object import PlacedObject
    from renderer.placement import Placement
    if not params["path"]:
        raise InputError("parameter 'path' is empty: choose an object file (OBJ, PLY, STL, OFF, GLB)")
    albedo = params["albedo"] if params["colour"] == "constant" else None
    path = ctx.resolve(params["path"])
    with NodeProgress(ctx.node_id, f"PRT precomputation of {Path(path).name}") as progress:
        obj = prepared_object(path, params["size_mm"], params["face_budget"], albedo, params["units"], progress)
    for w in getattr(obj, "mesh", obj).warnings:
        ctx.notes.append(w)
    placement = Placement(params["x"], params["y"], params["yaw"], params["scale"], params["z"]).validate()
    before = tuple(inputs.get("scene") or ())
    if any(p.name == ctx.node_id for p in before):
        raise InputError(f"object node {ctx.node_id!r} is already in the scene it is given (a cycle of scene links)")
    return {"object": obj, "placement": placement, "scene": before + (PlacedObject(ctx.node_id, obj, placement),)}


def _migrate_object(version: int, params: dict) -> dict:
    """Version 1 had no ``units``: OBJ, PLY, STL and OFF numbers were
    millimetres, glTF/GLB metres, and no size was corrected.  Keep that:
    ``units`` "m" for a glTF/GLB path, "mm" for any other (a named unit
    takes the file's numbers as they are)."""
    if version < 2:
        path = str(params.get("path", "")).lower()
        params.setdefault("units", "m" if path.endswith((".gltf", ".glb")) else "mm")
    return params


register(NodeSchema(
    type_id="object", title="Object", category="Scene",
    description="A virtual object standing on the floor: its file, position, yaw, scale and albedo. "
                "For several objects chain object nodes by their scene ports and connect the last "
                "scene to the PRT Render node's scene input.",
    execute=_object,
    inputs=(Port("scene", PortType.SCENE, "the objects placed before this one (chain object nodes)",
                 optional=True),),
    outputs=(Port("object", PortType.OBJECT, "mesh with its PRT precomputation (object frame)"),
             Port("placement", PortType.PLACEMENT, "position, yaw and scale on the floor"),
             Port("scene", PortType.SCENE, "the objects before this one and this one, named by node id")),
    params=(Param("path", "path", "$RESOURCES/objects/teapot.ply", "OBJ, PLY, STL, OFF, glTF or GLB file"),
            Param("x", "float", 0.0, "position on the floor, +X to the right (mm)", -1e6, 1e6),
            Param("y", "float", 0.0, "position on the floor, +Y away from the camera (mm)", -1e6, 1e6),
            Param("z", "float", 0.0, "height of the object's base above the floor (mm): 0 stands on the floor; "
                  "setting it on top of another object raises it", 0.0, 1e6),
            Param("yaw", "float", 0.0, "rotation about the vertical, anticlockwise from above (degrees)", -360.0, 360.0),
            Param("scale", "float", 1.0, "uniform scale", 0.001, 1000.0),
            Param("units", "choice", "auto",
                  "unit of an OBJ, PLY, STL or OFF file's numbers (glTF/GLB are metres): auto infers it from the "
                  "largest extent e (e >= 94.9: mm, 3 <= e < 94.9: cm, below 3: m) and scales an implausible size "
                  "(under 10 mm or over 20 m) to 300 mm with a note; a named unit takes the numbers as they are",
                  choices=("auto", "mm", "cm", "m", "inch")),
            Param("size_mm", "float", 0.0, "rescale so the largest extent is this size (0 keeps the file's size)",
                  0.0, 1e6),
            Param("colour", "choice", "file", "albedo from the file's colours/texture, or the constant below",
                  choices=("file", "constant")),
            Param("albedo", "floats", [0.8, 0.8, 0.8], "constant linear albedo (colour 'constant')", 0.0, 1.0, length=3),
            Param("face_budget", "int", 20000, "meshes with more faces are simplified for real time", 100, 10_000_000)),
    file_params=("path",),
    version=2,
    migrate=_migrate_object,
))


def _real_box(ctx, inputs, params):
    from renderer.real_boxes import RealBox
    box = RealBox.from_params(ctx.node_id, params).validate()
    before = tuple(inputs.get("scene") or ())
    if any(getattr(p, "name", None) == ctx.node_id for p in before):
        raise InputError(f"real box node {ctx.node_id!r} is already in the scene it is given (a cycle of scene links)")
    return {"scene": before + (box,)}


register(NodeSchema(
    type_id="real_box", title="Real Box", category="Scene",
    description="A box that stands in the photo (a real box, step or cupboard), marked by its size and place: "
                "a shadow catcher and holdout. It is never drawn; it takes the virtual objects' shadows, hides "
                "them and the floor behind it, and shadows them. Chain it into the objects' scene (its scene "
                "input from an object node, its scene output to the next object or to PRT Render's scene).",
    execute=_real_box,
    inputs=(Port("scene", PortType.SCENE, "the objects (and real boxes) before this one", optional=True),),
    outputs=(Port("scene", PortType.SCENE, "the scene given with this box added"),),
    params=(Param("x", "float", 400.0, "centre of the box's base on the floor, +X to the right (mm)", -1e6, 1e6),
            Param("y", "float", 0.0, "centre of the box's base on the floor, +Y away from the camera (mm)", -1e6, 1e6),
            Param("yaw", "float", 0.0, "rotation about the vertical, anticlockwise from above (degrees)",
                  -360.0, 360.0),
            Param("width_mm", "float", 300.0, "extent along the box's own X (mm)", 1.0, 1e6),
            Param("depth_mm", "float", 300.0, "extent along the box's own Y (mm)", 1.0, 1e6),
            Param("height_mm", "float", 300.0, "height (mm)", 1.0, 1e6)),
    version=1,
))
