"""Per-vertex albedo of a loaded mesh (:func:`renderer.objects.load_object`): from its
vertex colours or base-colour texture (sampled bilinearly, sRGB-decoded), placeholder
textures ignored, and the vertex welding and closedness checks that follow.
"""
from __future__ import annotations


import numpy as np
import trimesh
import trimesh.resolvers

from renderer.colour import srgb_to_linear


def _vertex_albedo(geom: trimesh.Trimesh, label: str, *,
                   linear_vertex_colours: bool = False) -> tuple[np.ndarray | None, str | None]:
    """Linear per-vertex albedo of one trimesh geometry, or None if it has no
    colour; plus a warning if a texture was there but unusable."""
    visual = geom.visual
    n = len(geom.vertices)
    if isinstance(visual, trimesh.visual.ColorVisuals):
        if visual.kind is None:
            return None, None
        rgb = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        return (rgb if linear_vertex_colours else srgb_to_linear(rgb)), None
    if not isinstance(visual, trimesh.visual.TextureVisuals):
        return None, None
    material = visual.material
    factor = np.ones(3)
    image = None
    if isinstance(material, trimesh.visual.material.PBRMaterial):
        image = material.baseColorTexture
        if material.baseColorFactor is not None:
            factor = np.asarray(material.baseColorFactor, dtype=np.float64)[:3] / 255.0
    elif isinstance(material, trimesh.visual.material.SimpleMaterial):
        image = material.image
        if image is None and material.diffuse is not None:
            # an OBJ material without a texture: its Kd (linear) is the albedo
            factor = np.asarray(material.diffuse, dtype=np.float64)[:3] / 255.0
    uv = visual.uv
    if _is_placeholder(image):
        # trimesh's stand-in for "UVs but no material": the file has no colour
        return None, None
    if image is None:
        if isinstance(material, (trimesh.visual.material.PBRMaterial,
                                 trimesh.visual.material.SimpleMaterial)):
            return np.broadcast_to(factor, (n, 3)).copy(), None
        return None, None
    if uv is None or len(uv) != n:
        return None, f"texture without per-vertex UVs in {label}: constant albedo used"
    try:
        texels = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
    except Exception as exc:  # PIL decodes lazily; a corrupt image fails here
        return None, f"texture could not be read ({type(exc).__name__}: {exc}): constant albedo used"
    return srgb_to_linear(_sample_bilinear(texels, np.asarray(uv, dtype=np.float64))) * factor, None


def _is_placeholder(image) -> bool:
    """True for the one-colour 2x2 image trimesh makes up (empty_material) when
    a file has UVs but no material; images read from files have a format."""
    if image is None or getattr(image, "format", None) is not None:
        return False
    if image.size != (2, 2):
        return False
    pixels = np.asarray(image.convert("RGBA")).reshape(-1, 4)
    return bool((pixels == pixels[0]).all())


def _sample_bilinear(texels: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup with wrap-around; ``uv`` in OpenGL convention (v = 0 is
    the image's bottom row, as trimesh stores UVs), texel centres at +0.5."""
    h, w = texels.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    x0, y0 = x0 % w, y0 % h
    top = texels[y0, x0] * (1 - fx) + texels[y0, x1] * fx
    bottom = texels[y1, x0] * (1 - fx) + texels[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def _weld_exact(verts: np.ndarray, colours: np.ndarray, faces: np.ndarray):
    """Merge vertices equal in position and albedo (an STL's per-face copies,
    say); vertices split by a colour seam stay apart.  Faces that become
    degenerate are kept: they are the file's."""
    key = np.concatenate([verts, colours], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # keep the file's vertex order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    keep = first[order]
    return verts[keep], colours[keep], rank[inverse.reshape(-1)][faces]


def _weld(verts: np.ndarray, faces: np.ndarray, colours: np.ndarray):
    """Merge vertices at identical positions (albedo averaged); drop faces that
    become degenerate."""
    _, first, inverse = np.unique(verts, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(first), 3))
    np.add.at(sums, inverse, colours)
    counts = np.bincount(inverse, minlength=len(first))[:, None]
    faces = inverse[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return verts[first], faces[keep], sums / counts


def _closed_and_consistent(verts: np.ndarray, faces: np.ndarray) -> bool:
    """Watertight with consistent winding, judged on positions only (seams of
    UVs or normals split vertices in files without opening the surface)."""
    welded = trimesh.Trimesh(vertices=verts, faces=faces, process=True)
    return bool(welded.is_watertight and welded.is_winding_consistent)
