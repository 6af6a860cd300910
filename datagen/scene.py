"""Random training scenes (paper 3.5) and their description.

World frame: right-handed, Z up, millimetres, the floor is the infinite plane
z = 0.  A scene holds

- 2–4 star-shaped objects of Eq. 17 (:func:`renderer.star_shape.star_shape_mesh`,
  icosphere subdivision 4), each turned by a random yaw and scaled so the
  largest extent of its bounding box is U(:data:`SIZE_RANGE_MM`) = U(250, 500) mm, standing on
  the floor (lowest point at z = 0) with its bounding-box centre uniform in
  x ∈ (−350, 350), y ∈ (−300, 450) mm, the part of the floor a tabletop camera
  of 3.5 frames.  Placements whose floor footprints (the xy bounding boxes;
  all objects stand on z = 0, so 3-D boxes overlap exactly when these do)
  overlap are rejected: up to 200 placements are tried for one set of
  shapes, then the shapes are drawn again.  The object whose bounding-box
  centre is nearest to the camera is the foreground (the virtual object);
- materials: every object is the GGX + Lambertian material of
  :mod:`datagen.brdf` with f0 = 0.04, GGX α ~ U(0.05, 1) and a wood texture of
  two random saturated colours (:mod:`datagen.wood`);
- the floor: grey Lambertian + GGX, albedo U(0.3, 0.5), α ~ U(0.02, 1), and
  0–3 rectangular patches (half sizes U(75, 300) mm, any orientation, centres
  in x ∈ (−500, 500), y ∈ (−500, 700) mm) of other materials: wood of random
  saturated colours, their own α;
- the camera: eye uniform in (−50, 50) × (−1300, −1100) × (600, 700) mm,
  looking at the origin with zero roll, vertical FOV U(46°, 48°);
- the lighting of :func:`datagen.lighting.random_lighting`.

Every draw comes from one ``numpy.random.Generator``, so a scene is a
function of its seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from renderer.camera import look_at_pose
from renderer.prt import vertex_normals
from renderer.star_shape import star_shape_mesh

from .brdf import DIELECTRIC_F0, MIN_ALPHA
from .lighting import LightSource, SceneLighting, random_lighting
from .wood import (
    TextureGrid,
    WoodParams,
    bake_object_texture,
    bake_patch_texture,
    random_wood,
)

SIZE_RANGE_MM = (250.0, 500.0)
OBJECT_REGION_MM = ((-350.0, 350.0), (-300.0, 450.0))
PATCH_REGION_MM = ((-500.0, 500.0), (-500.0, 700.0))
CAMERA_BOX_MM = ((-50.0, 50.0), (-1300.0, -1100.0), (600.0, 700.0))
FOV_RANGE_DEG = (46.0, 48.0)
FLOOR_ALBEDO_RANGE = (0.3, 0.5)
OBJECT_ALPHA_RANGE = (0.05, 1.0)
FLOOR_ALPHA_RANGE = (MIN_ALPHA, 1.0)
STAR_SUBDIVISIONS = 4
#: Gap kept between object footprints, mm.
FOOTPRINT_MARGIN_MM = 5.0


@dataclass
class SurfaceMaterial:
    """GGX + Lambertian material (see :mod:`datagen.brdf`).

    Attributes
    ----------
    alpha : float, GGX α.
    f0 : float, normal-incidence reflectance (0: Lambertian only).
    albedo : (3,) float, plain diffuse albedo, used when ``wood`` is None.
    wood : WoodParams or None, the texture's parameters.
    texture : TextureGrid or None, the baked texture (world frame for
        objects, patch-local for patches).
    """

    alpha: float
    f0: float = DIELECTRIC_F0
    albedo: tuple = (0.5, 0.5, 0.5)
    wood: WoodParams | None = None
    texture: TextureGrid | None = None

    def as_dict(self) -> dict:
        """JSON-ready record (texture grid left out: it follows from ``wood``)."""
        return {"ggx_alpha": self.alpha, "f0": self.f0, "albedo": list(self.albedo),
                "wood": None if self.wood is None else self.wood.as_dict()}


@dataclass
class SceneObject:
    """A placed mesh (world frame, mm)."""

    vertices: np.ndarray          #: (N, 3) float32 world positions
    faces: np.ndarray             #: (F, 3) int32
    normals: np.ndarray           #: (N, 3) float32 unit vertex normals
    material: SurfaceMaterial
    position: tuple = (0.0, 0.0)  #: bounding-box centre on the floor
    yaw_deg: float = 0.0
    size_mm: float = 0.0

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners (3,) float64 of the world bounding box."""
        return self.vertices.min(axis=0).astype(np.float64), self.vertices.max(axis=0).astype(np.float64)

    def as_dict(self) -> dict:
        lo, hi = self.bbox
        return {"position_mm": list(self.position), "yaw_deg": self.yaw_deg, "size_mm": self.size_mm,
                "bbox_mm": [lo.tolist(), hi.tolist()], "triangles": len(self.faces),
                "material": self.material.as_dict()}


@dataclass
class FloorPatch:
    """A rectangle on the floor with its own material."""

    centre: tuple        #: (x, y) mm
    half_size: tuple     #: (half width, half depth) mm
    angle: float         #: rotation about +Z, radians
    material: SurfaceMaterial

    def as_dict(self) -> dict:
        return {"centre_mm": list(self.centre), "half_size_mm": list(self.half_size),
                "angle_deg": math.degrees(self.angle), "material": self.material.as_dict()}


@dataclass
class Floor:
    """The infinite floor z = 0: a base material and patches (later ones on top)."""

    material: SurfaceMaterial
    patches: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"material": self.material.as_dict(), "patches": [p.as_dict() for p in self.patches]}


@dataclass
class CameraSpec:
    """Pinhole camera looking at ``target`` with zero roll."""

    eye: tuple
    fov_y_deg: float
    target: tuple = (0.0, 0.0, 0.0)

    def pose(self) -> np.ndarray:
        """(4, 4) float64 camera-to-world matrix (OpenGL camera frame)."""
        return look_at_pose(np.asarray(self.eye, dtype=np.float64), self.target, 0.0)

    def as_dict(self) -> dict:
        return {"eye_mm": list(self.eye), "target_mm": list(self.target), "fov_y_deg": self.fov_y_deg,
                "roll_deg": 0.0, "pose": self.pose().tolist()}


@dataclass
class Scene:
    """One training scene: objects (``objects[foreground]`` is the virtual one),
    floor (None: no floor at all, for tests), camera and lighting."""

    objects: list
    foreground: int
    floor: Floor | None
    camera: CameraSpec
    lighting: SceneLighting
    seed: int = 0

    @property
    def background_indices(self) -> list[int]:
        return [k for k in range(len(self.objects)) if k != self.foreground]

    def as_dict(self) -> dict:
        """JSON-ready description for the scene file's header."""
        return {"seed": self.seed, "camera": self.camera.as_dict(), "lighting": self.lighting.as_dict(),
                "foreground": self.foreground,
                "objects": [dict(o.as_dict(), role="foreground" if k == self.foreground else "background")
                            for k, o in enumerate(self.objects)],
                "floor": None if self.floor is None else self.floor.as_dict()}


def make_object(vertices: np.ndarray, faces: np.ndarray, material: SurfaceMaterial, *, position=(0.0, 0.0),
                yaw_deg: float = 0.0, size_mm: float = 0.0, bake: bool = True) -> SceneObject:
    """Place a mesh given in its own frame: turn by yaw about +Z, put its
    bounding-box centre at ``position`` and its lowest point on z = 0, and
    (if the material has wood) bake the texture over the placed box."""
    yaw = math.radians(yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = np.asarray(vertices, dtype=np.float64) @ rot.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = 0.5 * (lo + hi)
    v = v - np.array([centre[0] - position[0], centre[1] - position[1], lo[2]])
    f = np.asarray(faces, dtype=np.int32)
    v32 = v.astype(np.float32)
    if bake and material.wood is not None:
        material.texture = bake_object_texture(material.wood, v.min(axis=0), v.max(axis=0))
    return SceneObject(v32, f, vertex_normals(v32, f), material, (float(position[0]), float(position[1])),
                       float(yaw_deg), float(size_mm))


def _footprints_overlap(boxes: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    m = FOOTPRINT_MARGIN_MM
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            (lo1, hi1), (lo2, hi2) = boxes[i], boxes[j]
            if (lo1[0] < hi2[0] + m and lo2[0] < hi1[0] + m and lo1[1] < hi2[1] + m and lo2[1] < hi1[1] + m):
                return True
    return False


def _draw_objects(rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Shapes turned by their yaw about +Z and then scaled so the largest
    extent of their (world-aligned) bounding box is their size:
    (vertices, faces, size, yaw)."""
    out = []
    for _ in range(int(rng.integers(2, 5))):
        size = float(rng.uniform(*SIZE_RANGE_MM))
        v, f = star_shape_mesh(rng, subdivisions=STAR_SUBDIVISIONS)
        yaw = float(rng.uniform(0.0, 360.0))
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        v = v @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
        v *= size / float(np.ptp(v, axis=0).max())
        out.append((v, f, size, yaw))
    return out


def _place(rng, shapes) -> list[tuple[float, float]] | None:
    halves = [0.5 * np.ptp(v[:, :2], axis=0) for v, _, _, _ in shapes]
    (x0, x1), (y0, y1) = OBJECT_REGION_MM
    for _ in range(200):
        pos = [(float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))) for _ in shapes]
        boxes = [(np.array(p) - h, np.array(p) + h) for p, h in zip(pos, halves)]
        if not _footprints_overlap(boxes):
            return pos
    return None


def random_object_material(rng: np.random.Generator) -> SurfaceMaterial:
    """GGX + Lambertian with α ~ U(0.05, 1), f0 = 0.04 and a saturated wood texture."""
    return SurfaceMaterial(alpha=float(rng.uniform(*OBJECT_ALPHA_RANGE)), f0=DIELECTRIC_F0,
                           wood=random_wood(rng))


def random_floor(rng: np.random.Generator) -> Floor:
    """Grey floor of albedo U(0.3, 0.5) and α U(0.02, 1) with 0–3 wood patches."""
    rho = float(rng.uniform(*FLOOR_ALBEDO_RANGE))
    base = SurfaceMaterial(alpha=float(rng.uniform(*FLOOR_ALPHA_RANGE)), f0=DIELECTRIC_F0, albedo=(rho, rho, rho))
    patches = []
    (x0, x1), (y0, y1) = PATCH_REGION_MM
    for _ in range(int(rng.integers(0, 4))):
        centre = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
        half = (float(rng.uniform(75, 300)), float(rng.uniform(75, 300)))
        angle = float(rng.uniform(0.0, math.pi))
        mat = SurfaceMaterial(alpha=float(rng.uniform(*FLOOR_ALPHA_RANGE)), f0=DIELECTRIC_F0,
                              wood=random_wood(rng, value_range=(0.15, 0.8)))
        mat.texture = bake_patch_texture(mat.wood, np.array(half))
        patches.append(FloorPatch(centre, half, angle, mat))
    return Floor(base, patches)


def random_camera(rng: np.random.Generator) -> CameraSpec:
    """Eye uniform in the box of 3.5, looking at the origin, FOV U(46°, 48°)."""
    eye = tuple(float(rng.uniform(lo, hi)) for lo, hi in CAMERA_BOX_MM)
    return CameraSpec(eye=eye, fov_y_deg=float(rng.uniform(*FOV_RANGE_DEG)))


def random_scene(rng: np.random.Generator, sources: list[LightSource], *, seed: int = 0) -> Scene:
    """Draw one training scene (see the module docstring) from ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The scene's only source of randomness.
    sources : list of LightSource
        Training light sources (held-out maps removed).
    seed : int
        Recorded in the scene (the seed ``rng`` was made from).
    """
    camera = random_camera(rng)
    while True:
        shapes = _draw_objects(rng)
        positions = _place(rng, shapes)
        if positions is not None:
            break
    objects = []
    for (v, f, size, yaw), p in zip(shapes, positions):
        obj = make_object(v, f, random_object_material(rng), position=p, size_mm=size)
        obj.yaw_deg = yaw  # already applied to the vertices
        objects.append(obj)
    eye = np.asarray(camera.eye)
    dist = [np.linalg.norm(0.5 * (o.bbox[0] + o.bbox[1]) - eye) for o in objects]
    floor = random_floor(rng)
    lighting = random_lighting(rng, sources)
    return Scene(objects, int(np.argmin(dist)), floor, camera, lighting, seed)
