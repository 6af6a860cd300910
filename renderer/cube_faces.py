"""Cube-map lighting from six face images (issue 17 item 4): ARKit-style
environment probes and the usual ``px nx py ny pz nz`` exports of HDR tools.

A folder holds one image per face, named by its stem (any case, any image
format the loader reads: EXR, HDR, PNG, JPEG, TIFF): ``px`` = +X, ``nx`` =
−X, ``py`` = +Y, ``ny`` = −Y, ``pz`` = +Z, ``nz`` = −Z of the OpenGL cube
map convention (+Y up; ARKit's and ARCore's world frame, where a camera with
the identity pose looks along −Z), faces laid out as
:func:`renderer.sh.cubemap_directions` says.  8-bit faces are decoded from
sRGB to linear like every photo.  :func:`cube_lighting` projects them onto
the SH basis in our world frame (:data:`renderer.sh.GL_TO_WORLD`: up to +Z,
the GL −Z to +Y), per channel, with each texel's exact solid angle.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError

#: File stem of each face and its GL face name.
FACE_STEMS = {"px": "+X", "nx": "-X", "py": "+Y", "ny": "-Y", "pz": "+Z", "nz": "-Z"}
#: Image suffixes read as faces.
FACE_SUFFIXES = (".exr", ".hdr", ".png", ".jpg", ".jpeg", ".tif", ".tiff")


def face_files(folder: str | Path) -> dict[str, Path]:
    """The six face files of a folder by GL face name, or :class:`InputError` naming the
    folder and the face that is missing or given twice."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of cube-map faces (px nx py ny pz nz)")
    found: dict[str, list[Path]] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in FACE_SUFFIXES and p.stem.lower() in FACE_STEMS:
            found.setdefault(FACE_STEMS[p.stem.lower()], []).append(p)
    for stem, face in FACE_STEMS.items():
        if face not in found:
            raise InputError(f"{folder}: no cube-map face '{stem}' (expected px nx py ny pz nz images)")
        if len(found[face]) > 1:
            raise InputError(f"{folder}: face '{stem}' given twice ({', '.join(p.name for p in found[face])})")
    return {face: paths[0] for face, paths in found.items()}


def read_cube_faces(folder: str | Path, max_pixels: int = 16_000_000) -> dict[str, np.ndarray]:
    """The six faces as linear RGB (N, N, 3) float32 by GL face name; :class:`InputError` for a
    face that is not square or not the size of the others (naming the file)."""
    from .image_io import read_image
    faces, size = {}, None
    for face, path in face_files(folder).items():
        rgb = read_image(path, max_pixels=max_pixels).rgb
        h, w = rgb.shape[:2]
        if h != w:
            raise InputError(f"{path}: a cube-map face must be square, this one is {w}×{h}")
        if size is not None and h != size:
            raise InputError(f"{path}: {w}×{h}, but the other faces are {size}×{size}")
        size = h
        faces[face] = rgb
    return faces


def cube_lighting(folder: str | Path) -> np.ndarray:
    """RGB SH lighting (9, 3) float64 (our world frame, radiance) of a folder of six faces."""
    from .sh import project_cubemap
    return project_cubemap(read_cube_faces(folder))
