"""Virtual objects: import from mesh files, normalisation and simplification.

A :class:`Mesh` is in its *object frame*: millimetres, Z up, centred in x and
y at the origin (bounding-box centre) with its lowest point at z = 0, so that
placing it on the floor (SPEC section 1 "object placement") is a yaw, a
uniform scale and a translation in x and y.

Import (:func:`load_object`) goes through trimesh for OBJ, PLY, STL, OFF and
glTF/GLB.  Units and axes:

* glTF/GLB are metres and +Y up by the glTF specification: they are scaled by
  1000 to millimetres and turned +Y up -> +Z up by a +90 degree rotation about
  X, ``(x, y, z) -> (x, -z, y)``, which also turns the asset's front (+Z in
  glTF) to face -Y, towards the camera of a photo.
* OBJ, PLY, STL and OFF carry no units or axes: their numbers are in the
  unit ``units`` names (:data:`UNITS_MM`: ``"mm"``, ``"cm"``, ``"m"``,
  ``"inch"``; mm when None, the default, as before units existed) and Z is up.
  ``units="auto"`` infers the unit from the largest extent ``e`` of the
  file's numbers (:func:`infer_units`): the metric unit that puts ``e``
  closest, as a ratio, to :data:`TYPICAL_MM` (300 mm, a tabletop or room
  object), i.e. ``e >= 300/sqrt(10) ~ 94.9`` is mm, ``3 <= e < 94.9`` is
  cm, ``e < 3`` is m; inches are never inferred (they would take
  1.9 <= e < 18.8 from cm and m).  glTF/GLB are metres whatever ``units``
  says.
* An implausible size (largest extent under 10 mm or over 20 m,
  :data:`PLAUSIBLE_MM`) with ``units="auto"`` is scaled to
  :data:`SENSIBLE_MM` (300 mm) with a note in ``Mesh.warnings`` saying so
  and how to undo it (set ``units`` to use the file's numbers as they are,
  or ``size_mm``); with a named unit the size is kept and the note only
  names the likely cause.  ``size_mm`` rescales any file to a known size
  instead (no inference, no note).

Colour: per-vertex colours are decoded to linear albedo (8-bit sRGB in OBJ,
PLY and OFF; glTF's COLOR_0 is linear by its specification and is only
rescaled); a base colour texture is sampled (bilinearly, sRGB decoded, times glTF's linear
``baseColorFactor``) at each vertex's UV; an OBJ material without texture
gives its ``Kd`` (taken as linear).  Otherwise, or when ``albedo`` is given,
the albedo is constant (default 0.8 grey, linear).  Albedo is clamped to
[0, 1].  Colours live on vertices only, so texture detail between vertices is
lost.

Hostile or huge files: a mesh of more than ``max_faces`` faces (default
:data:`DEFAULT_MAX_FACES`) is refused before the heavy work, from the file's
header where it states the count (PLY, OFF, binary STL; OBJ by a quick count
of its face lines) or right after parsing.  Material libraries, textures and
external buffers are read only from inside the mesh's own folder
(:class:`ConfinedResolver`): an absolute path, a URL, ``..`` or a symbolic
link leading out is refused without being opened, with a warning, and the
mesh loads with a plain albedo.

Modules: the loader, units and simplification are here; the companion-file
resolver is :mod:`renderer.mesh_resolver`, the diagnostics of unreadable
files :mod:`renderer.mesh_checks`, and the per-vertex albedo
:mod:`renderer.mesh_albedo` (their names are importable from here).

Size: the loader of every mesh format with its units and limits; the resolver, the diagnostics and the albedo are in their own modules.
"""
from __future__ import annotations

import hashlib
import logging
import re
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh
import trimesh.resolvers

from renderer.errors import InputError

#: Albedo (linear RGB) of objects whose file has no colour.
DEFAULT_ALBEDO = (0.8, 0.8, 0.8)
#: File suffixes :func:`load_object` reads, and trimesh's name for each.
SUPPORTED_SUFFIXES = {".obj": "obj", ".ply": "ply", ".stl": "stl", ".off": "off",
                      ".gltf": "gltf", ".glb": "glb"}
#: Faces :func:`load_object` reads at most by default (a 5-million-face mesh
#: takes minutes and gigabytes to import).
DEFAULT_MAX_FACES = 2_000_000
#: Warning text for geometry whose shadowing/occlusion may be wrong.
OPEN_MESH_WARNING = "open or non-manifold: shadowing transfer may be unreliable"
#: Millimetres per unit of the units an OBJ, PLY, STL or OFF file may be in.
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4}
#: The ``units`` a load accepts: ``"auto"`` (:func:`infer_units`) or a key of :data:`UNITS_MM`.
UNIT_CHOICES = ("auto", "mm", "cm", "m", "inch")
#: The units ``"auto"`` chooses between (inches are never inferred).
INFERRED_UNITS = ("mm", "cm", "m")
#: Largest extent (mm) :func:`infer_units` aims at: a tabletop or room object.
TYPICAL_MM = 300.0
#: Plausible largest extent of an object, mm: 10 mm to 20 m.
PLAUSIBLE_MM = (10.0, 20000.0)
#: Largest extent (mm) an implausibly sized object is scaled to under ``units="auto"``.
SENSIBLE_MM = 300.0

_GLTF_SUFFIXES = (".gltf", ".glb")
#: glTF (metres, +Y up) -> object frame (millimetres, +Z up).
_GLTF_TO_WORLD = np.array([[1.0, 0.0, 0.0, 0.0],
                           [0.0, 0.0, -1.0, 0.0],
                           [0.0, 1.0, 0.0, 0.0],
                           [0.0, 0.0, 0.0, 1.0]]) @ np.diag([1000.0, 1000.0, 1000.0, 1.0])
#: trimesh reports unreadable textures and material libraries only through
#: its debug log (trimesh.util); these are its messages in 5.2.
_TEXTURE_PROBLEM = re.compile(r"(failed to load image|unable to load image|unable to load materials"
                              r"|specified material .* not loaded)", re.IGNORECASE)
_log = logging.getLogger(__name__)


@dataclass
class Mesh:
    """A triangle mesh with per-vertex albedo, in the object frame.

    Attributes
    ----------
    vertices : (N, 3) float32
        Millimetres, object frame (Z up, lowest point z = 0 once normalised).
    faces : (F, 3) int32
        Vertex indices, counter-clockwise seen from outside.
    albedo : (N, 3) float32
        Linear RGB albedo in [0, 1] per vertex.
    name : str
        Display name (the file's stem for imported objects).
    source : str
        Where it came from (a path, or a description for generated meshes).
    warnings : list of str
        Problems a user should know about that did not prevent loading.
    units : str
        The unit the file's numbers were read in (``"m"`` for glTF; ``""``
        for generated meshes and for ``size_mm`` loads).
    rescaled : bool
        True when an implausible size was scaled to :data:`SENSIBLE_MM`.
    """

    vertices: np.ndarray
    faces: np.ndarray
    albedo: np.ndarray
    name: str = ""
    source: str = ""
    warnings: list[str] = field(default_factory=list)
    units: str = ""
    rescaled: bool = False

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32).reshape(-1, 3)
        self.albedo = np.ascontiguousarray(self.albedo, dtype=np.float32).reshape(-1, 3)
        if len(self.albedo) != len(self.vertices):
            raise ValueError(f"Mesh {self.name!r}: {len(self.albedo)} albedo rows for "
                             f"{len(self.vertices)} vertices")

    def content_hash(self) -> str:
        """SHA-256 (hex) of the vertex and face bytes (float32, int32, C order).

        Identifies the geometry, e.g. for caching precomputed transfer;
        albedo, name and warnings do not enter it.
        """
        h = hashlib.sha256()
        h.update(self.vertices.tobytes())
        h.update(self.faces.tobytes())
        return h.hexdigest()

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float32: per-axis minimum and maximum of the vertices, mm."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


def infer_units(extent: float) -> str:
    """The unit ``units="auto"`` reads a file's numbers in, from its largest extent.

    The unit of :data:`INFERRED_UNITS` (mm, cm, m) whose size for ``extent``
    is closest, as a ratio (``|log(extent * mm_per_unit / TYPICAL_MM)|``),
    to :data:`TYPICAL_MM`; a tie goes to the smaller unit.  So ``extent``
    >= 94.87 is mm, 3 <= ``extent`` < 94.87 is cm, below 3 is m.

    Parameters
    ----------
    extent : float
        Largest bounding-box extent in the file's own numbers (> 0).

    Returns
    -------
    str
        A key of :data:`UNITS_MM`.
    """
    e = float(extent)
    return min(INFERRED_UNITS, key=lambda u: abs(np.log(e * UNITS_MM[u] / TYPICAL_MM)))


def load_object(path, *, size_mm: float | None = None, albedo=None,
                face_budget: int | None = None, max_faces: int | None = DEFAULT_MAX_FACES,
                progress: Callable[[str, float], None] | None = None, units: str | None = None) -> Mesh:
    """Read a mesh file into a normalised :class:`Mesh`.

    Parameters
    ----------
    path : str or Path
        OBJ, PLY, STL, OFF, glTF or GLB file.  A scene with several meshes is
        merged into one, each placed by its node transform.
    size_mm : float, optional
        Scale uniformly so the largest bounding-box extent is this many
        millimetres.  None keeps the file's size (in ``units``; glTF metres
        converted).
    albedo : (3,) float, optional
        Constant linear albedo in [0, 1], overriding the file's colours.
    face_budget : int, optional
        If the mesh has more faces, it is simplified (:func:`simplify`).
    max_faces : int or None
        Refuse files of more faces than this (default
        :data:`DEFAULT_MAX_FACES`), checked from the header where the
        format states it and again right after parsing, before the colour,
        welding and simplification work.  None: no cap.
    progress : callable(stage, fraction), optional
        Called at each stage of the import (``"reading"``, ``"colours"``,
        ``"welding"``, ``"checking"``, ``"simplifying"``, ``"done"``) with
        the fraction of the work done before it (0 to 1), e.g. to drive a
        progress bar for large files.
    units : str, optional
        One of :data:`UNIT_CHOICES`: the unit of an OBJ, PLY, STL or OFF
        file's numbers (None, the default: mm, and glTF metres, as before
        units existed), or ``"auto"`` to infer it
        (:func:`infer_units`) and scale an implausible size to
        :data:`SENSIBLE_MM` (see the module notes).  glTF/GLB are metres
        whatever it says.  Ignored when ``size_mm`` is given.

    Returns
    -------
    Mesh
        Centred in x, y (bounding-box centre at the origin), lowest point at
        z = 0; ``source`` is the path, ``name`` its stem; ``units`` the unit
        read, ``rescaled`` whether an implausible size was corrected.

    Raises
    ------
    InputError
        Naming the file: missing, unsupported, unreadable or corrupt, without
        a triangle mesh (empty, or a point cloud), with NaN/inf vertices,
        of degenerate size or with more than ``max_faces`` faces (the message
        offers decimation); or naming the bad argument.

    Notes
    -----
    Not failures but entries in ``Mesh.warnings``: a texture or material
    library that cannot be read (the albedo then falls back to constant), a
    material, texture or buffer reference outside the mesh's folder (refused
    unopened, :class:`ConfinedResolver`), and open or non-manifold geometry
    (:data:`OPEN_MESH_WARNING`).
    """
    path = Path(path)
    label = str(path)
    constant = None if albedo is None else _check_albedo(albedo)
    if size_mm is not None and not _positive_finite(size_mm):
        raise InputError(f"{label}: size_mm must be a positive number of millimetres, got {size_mm!r}")
    if units is not None and units not in UNIT_CHOICES:
        raise InputError(f"{label}: units must be one of {', '.join(UNIT_CHOICES)}, got {units!r}")
    if face_budget is not None and not (isinstance(face_budget, (int, np.integer))
                                        and not isinstance(face_budget, bool) and face_budget >= 1):
        raise InputError(f"{label}: face_budget must be a positive integer, got {face_budget!r}")
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(f"{label}: unsupported object format {path.suffix!r} "
                         f"(supported: {', '.join(sorted(SUPPORTED_SUFFIXES))})")
    if max_faces is not None and not (isinstance(max_faces, (int, np.integer))
                                      and not isinstance(max_faces, bool) and max_faces >= 1):
        raise InputError(f"{label}: max_faces must be a positive integer or None, got {max_faces!r}")
    if not path.is_file():
        raise InputError(f"{label}: file not found")
    report = progress if progress is not None else (lambda stage, fraction: None)

    report("reading", 0.0)
    if max_faces is not None:
        stated = _stated_face_count(path, suffix, max_faces)
        if stated is not None and stated > max_faces:
            raise InputError(_too_many_faces(label, stated, max_faces, face_budget, "its header states"))
    warnings: list[str] = []
    resolver = ConfinedResolver(path)
    with _collect_trimesh_problems() as problems:
        try:
            scene = trimesh.load(str(path), file_type=SUPPORTED_SUFFIXES[suffix],
                                 force="scene", process=False, resolver=resolver)
        except Exception as exc:  # trimesh raises many types on bad data
            refused = f"; refused references: {', '.join(resolver.refused)}" if resolver.refused else ""
            raise InputError(_unreadable(label, path, suffix, exc) + refused) from exc
    for ref in resolver.refused:
        note = (f"{label}: material/texture reference {ref} refused, only files inside the mesh's folder "
                f"are read; plain albedo used instead")
        _log.warning(note)
        warnings.append(note)
    if problems and constant is None and not resolver.refused:
        warnings.append(f"texture or material could not be read ({problems[0]}): "
                        f"constant albedo used instead")
    if max_faces is not None:
        parsed = sum(len(scene.geometry[g].faces) for _, g in
                     (scene.graph[n] for n in scene.graph.nodes_geometry)
                     if isinstance(scene.geometry[g], trimesh.Trimesh))
        if parsed > max_faces:
            raise InputError(_too_many_faces(label, parsed, max_faces, face_budget, "it has"))
    report("colours", 0.4)

    parts_v, parts_f, parts_c = [], [], []
    point_clouds = 0
    offset = 0
    for node in scene.graph.nodes_geometry:
        transform, geom_name = scene.graph[node]
        geom = scene.geometry[geom_name]
        if not isinstance(geom, trimesh.Trimesh):
            point_clouds += isinstance(geom, trimesh.PointCloud)
            continue
        verts = np.asarray(geom.vertices, dtype=np.float64)
        faces = np.asarray(geom.faces, dtype=np.int64)
        if len(verts) == 0 or len(faces) == 0:
            continue
        if verts.ndim != 2 or verts.shape[1] != 3:   # e.g. a file cut in the middle of a vertex line
            raise InputError(_unreadable(label, path, suffix, None))
        if not np.isfinite(verts).all():
            raise InputError(f"{label}: vertex coordinates contain NaN or infinity")
        if faces.min() < 0 or faces.max() >= len(verts):
            raise InputError(f"{label}: face indices out of range")
        if suffix in _GLTF_SUFFIXES:
            transform = _GLTF_TO_WORLD @ transform
        verts = trimesh.transformations.transform_points(verts, transform)
        if np.linalg.det(transform[:3, :3]) < 0:  # a mirroring node turns faces inside out
            faces = faces[:, ::-1]
        colours, failed = (None, None) if constant is not None else \
            _vertex_albedo(geom, label, linear_vertex_colours=suffix in _GLTF_SUFFIXES)
        if failed:
            warnings.append(failed)
        parts_v.append(verts)
        parts_f.append(faces + offset)
        parts_c.append(colours)
        offset += len(verts)
    if not parts_v:
        if point_clouds:
            raise InputError(f"{label}: has no faces (a point cloud), a surface mesh is needed")
        raise InputError(f"{label}: contains no triangle mesh (empty or unreadable)")

    verts = np.concatenate(parts_v)
    faces = np.concatenate(parts_f)
    if not np.isfinite(verts).all():
        raise InputError(f"{label}: vertex coordinates overflow after the node transforms")
    if constant is not None:
        colours = np.broadcast_to(constant, verts.shape)
    else:
        colours = np.concatenate([np.broadcast_to(DEFAULT_ALBEDO, (len(v), 3)) if c is None else c
                                  for v, c in zip(parts_v, parts_c)])
    colours = np.clip(colours, 0.0, 1.0)

    report("welding", 0.5)
    # Only the referenced vertices define the object's extent.
    used = np.unique(faces)
    extent = np.ptp(verts[used], axis=0)
    if extent.max() <= max(1e-6, 1e-9 * float(np.abs(verts[used]).max())):
        raise InputError(f"{label}: degenerate size (all extents are ~0: {extent.max():.3g})")
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    verts, colours, faces = _weld_exact(verts[used], colours[used], remap[faces])

    read_units, rescaled = "", False
    if size_mm is None:
        verts, read_units, size_mm, note = _apply_units(verts, path, units)
        rescaled = size_mm is not None
        if note:
            warnings.append(note)
    verts = normalise_vertices(verts, size_mm)
    report("checking", 0.6)
    if not _closed_and_consistent(verts, faces):
        warnings.append(OPEN_MESH_WARNING)
    mesh = Mesh(verts, faces, colours, name=path.stem, source=label, warnings=warnings,
                units=read_units, rescaled=rescaled)
    if face_budget is not None and len(mesh.faces) > face_budget:
        report("simplifying", 0.7)
        mesh = simplify(mesh, face_budget)
    report("done", 1.0)
    return mesh


def normalise_vertices(vertices, size_mm: float | None = None) -> np.ndarray:
    """Put vertices in the object frame.

    Translates so the bounding box is centred at x = y = 0 with its lowest
    point at z = 0; if ``size_mm`` is given, first scales uniformly so the
    largest bounding-box extent is ``size_mm``.

    Parameters
    ----------
    vertices : (N, 3) float
        Millimetres.

    Returns
    -------
    (N, 3) float64.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if size_mm is not None:
        v = v * (float(size_mm) / np.ptp(v, axis=0).max())
    lo, hi = v.min(axis=0), v.max(axis=0)
    return v - np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, lo[2]])


def simplify(mesh: Mesh, face_budget: int) -> Mesh:
    """Quadric-error decimation (open3d) to at most ``face_budget`` faces.

    Vertices at the same position are welded first (averaging their albedo)
    so that seams of the file do not stop the decimation.  open3d carries the
    vertex colours through the decimation (collapsed vertices average them),
    which keeps the albedo.  The result is re-normalised (lowest point z = 0,
    centred) because collapses move vertices slightly.

    Parameters
    ----------
    mesh : Mesh
    face_budget : int
        Maximum number of faces, >= 1.

    Returns
    -------
    Mesh with ``<= face_budget`` faces; ``mesh`` itself if it already fits.
    """
    import open3d as o3d

    if not (isinstance(face_budget, (int, np.integer)) and face_budget >= 1):
        raise InputError(f"{mesh.source or mesh.name}: face_budget must be a positive integer, got {face_budget!r}")
    if len(mesh.faces) <= face_budget:
        return mesh
    verts, faces, colours = _weld(mesh.vertices.astype(np.float64), mesh.faces.astype(np.int64),
                                  mesh.albedo.astype(np.float64))
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(faces))
    o3.vertex_colors = o3d.utility.Vector3dVector(colours)
    target = int(face_budget)
    out_faces = np.zeros((0, 3), dtype=np.int64)
    # open3d may stop a little above the target: tighten it until it fits.
    for _ in range(8):
        out = o3.simplify_quadric_decimation(target_number_of_triangles=target)
        out.remove_degenerate_triangles()
        out.remove_unreferenced_vertices()
        out_faces = np.asarray(out.triangles, dtype=np.int64)
        if len(out_faces) <= face_budget:
            break
        target = max(1, int(target * face_budget / len(out_faces)) - 1)
    if len(out_faces) == 0 or len(out_faces) > face_budget:
        raise InputError(f"{mesh.source or mesh.name}: cannot simplify to {face_budget} faces")
    out_verts = normalise_vertices(np.asarray(out.vertices))
    out_colours = np.clip(np.asarray(out.vertex_colors), 0.0, 1.0)
    warnings = list(mesh.warnings)
    if OPEN_MESH_WARNING not in warnings and not _closed_and_consistent(out_verts, out_faces):
        warnings.append(OPEN_MESH_WARNING)
    return Mesh(out_verts, out_faces, out_colours, name=mesh.name, source=mesh.source,
                warnings=warnings, units=mesh.units, rescaled=mesh.rescaled)


# --------------------------------------------------------------------- helpers
def _apply_units(verts: np.ndarray, path: Path, units: str):
    """Vertices in millimetres from the file's numbers, the unit read, the
    size to rescale to (None: keep) and a note for the user (or None).

    glTF vertices come already in millimetres (metres by the specification,
    :data:`_GLTF_TO_WORLD`).  See the module notes for the rule."""
    name = path.name
    extent = float(np.ptp(verts, axis=0).max())
    gltf = path.suffix.lower() in _GLTF_SUFFIXES
    note = None
    if gltf:
        unit, mm = "m", verts
        if units not in (None, "auto", "m"):
            note = (f"{name}: glTF/GLB files are in metres by their specification; units '{units}' applies to "
                    f"OBJ, PLY, STL and OFF only (set size_mm for another size)")
        size = extent
    else:
        unit = infer_units(extent) if units == "auto" else (units or "mm")
        mm = verts * UNITS_MM[unit]
        size = extent * UNITS_MM[unit]
        if units == "auto" and unit != "mm":
            note = (f"{name}: units inferred as {unit} (largest extent {extent:.4g} in the file, "
                    f"so {_mm_text(size)}); set units to read it in another unit")
    lo, hi = PLAUSIBLE_MM
    if lo <= size <= hi:
        return mm, unit, None, note
    what = "under 10 mm" if size < lo else "over 20 m"
    read = f"in {unit}" if not gltf else "in metres (glTF)"
    if units == "auto":
        return mm, unit, SENSIBLE_MM, (
            f"{name}: its largest extent is {_mm_text(size)} read {read}, {what}, an implausible size for an "
            f"object: scaled to {SENSIBLE_MM:g} mm. To undo, set units to the file's unit "
            f"(mm, cm, m or inch) to take its numbers as they are, or size_mm to the size you want")
    return mm, unit, None, (
        f"{name}: its largest extent is {_mm_text(size)} read {read}, {what}: probably not the file's unit. "
        f"Set units to auto (infers the unit), cm, m or inch, or size_mm to the size you want")


def _mm_text(mm: float) -> str:
    """A size for a note: '0.8 mm', '250 mm', '3.2 m', '2e+03 km'."""
    if mm >= 1e6:
        return f"{mm / 1e6:.3g} km"
    if mm >= 1000:
        return f"{mm / 1000:.3g} m"
    return f"{mm:.3g} mm"


def _positive_finite(x) -> bool:
    try:
        return bool(np.isfinite(x) and x > 0)
    except TypeError:
        return False


def _check_albedo(albedo) -> np.ndarray:
    a = np.asarray(albedo, dtype=np.float64).reshape(-1)
    if a.shape == (1,):
        a = np.repeat(a, 3)
    if a.shape != (3,) or not np.isfinite(a).all() or (a < 0).any() or (a > 1).any():
        raise InputError(f"object albedo: need 3 linear values in [0, 1], got {albedo!r}")
    return a


@contextmanager
def _collect_trimesh_problems():
    """Collect trimesh's debug messages about textures/materials during a load
    without letting its debug output reach the application's log."""
    logger = logging.getLogger("trimesh.util")
    problems: list[str] = []
    old_level = logger.level
    passing = logger.getEffectiveLevel()

    def _filter(record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if _TEXTURE_PROBLEM.search(message):
            problems.append(message)
        return record.levelno >= passing

    logger.addFilter(_filter)
    logger.setLevel(logging.DEBUG)
    try:
        yield problems
    finally:
        logger.setLevel(old_level)
        logger.removeFilter(_filter)


# The resolver, the file diagnostics and the albedo have their own modules (importable from here).
from .mesh_albedo import (_closed_and_consistent, _is_placeholder, _sample_bilinear, _vertex_albedo,  # noqa: E402,F401
                          _weld, _weld_exact)
from .mesh_checks import (_count_lines, _obj_problem, _stated_face_count, _too_many_faces,  # noqa: E402,F401
                          _unreadable)
from .mesh_resolver import ConfinedResolver  # noqa: E402,F401
