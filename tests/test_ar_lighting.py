"""AR platforms' lighting (issue 17 item 4): the estimate out in ARCore's layout
(the inverse of the import, checked against Google's sample shader), and
ARKit-style cube maps (six faces) in, through the one tested cube projection,
agreeing with the equirect projection of the same environment."""
from __future__ import annotations

import numpy as np
import pytest

from nodes.evaluate import Evaluator
from nodes.graph import Graph
from renderer.arcore import ARCORE_SAMPLE_FACTORS, ARCORE_TO_WORLD, from_arcore, to_arcore
from renderer.cube_faces import FACE_STEMS, cube_lighting, face_files
from renderer.errors import InputError
from renderer.image_io import write_image
from renderer.sh import (GL_TO_WORLD, SH_COUNT, cubemap_directions, eval_irradiance, eval_radiance,
                         equirect_directions, fibonacci_sphere, project_equirect, sh_basis)


def _shader(a27, normals_arcore):
    x, y, z = normals_arcore.T
    p = np.stack([np.ones_like(x), y, z, x, y * x, y * z, 3 * z * z - 1, z * x, x * x - y * y], axis=1)
    return (p * ARCORE_SAMPLE_FACTORS) @ np.asarray(a27).reshape(9, 3)


def test_arcore_export_round_trips_and_lights_googles_shader_as_we_do():
    rng = np.random.default_rng(5)
    c = rng.normal(size=(SH_COUNT, 3))
    a27 = to_arcore(c)
    assert a27.shape == (27,)
    np.testing.assert_allclose(from_arcore(a27), c, atol=1e-12)
    np.testing.assert_allclose(to_arcore(from_arcore(a27)), a27, atol=1e-12)
    normals = fibonacci_sphere(400)                                  # ARCore's frame
    np.testing.assert_allclose(_shader(a27, normals), eval_irradiance(c, normals @ ARCORE_TO_WORLD.T),
                               atol=2e-6 * np.abs(c).sum())     # the sample's 6-digit factors
    # An analytic light: a sky brighter straight up (our +Z) is brighter along ARCore's +Y.
    sky = np.zeros((SH_COUNT, 3))
    sky[0], sky[2] = 1.0, 0.8
    up, down = _shader(to_arcore(sky), np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]))
    assert np.all(up > down)
    with pytest.raises(InputError, match="9 x 3"):
        to_arcore(np.zeros(9))


def _faces_of(c_rgb, n=24):
    """Cube faces (GL frame) of the band-limited radiance Σ c_i Y_i."""
    dirs = cubemap_directions(n)                                      # world directions per face
    return {face: np.stack([eval_radiance(c_rgb[:, k], d.reshape(-1, 3)).reshape(n, n) for k in range(3)],
                           axis=-1).astype(np.float32) for face, d in dirs.items()}


def _write_faces(folder, faces, suffix=".exr"):
    folder.mkdir()
    names = {v: k for k, v in FACE_STEMS.items()}
    for face, img in faces.items():
        write_image(folder / f"{names[face]}{suffix}", img)
    return folder


def test_a_folder_of_six_faces_is_the_lighting_it_shows(tmp_path):
    rng = np.random.default_rng(2)
    c = rng.normal(size=(SH_COUNT, 3)) * 0.3
    c[0] += 2.0
    folder = _write_faces(tmp_path / "probe", _faces_of(c))
    np.testing.assert_allclose(cube_lighting(folder), c, atol=0.01)
    # The same environment as an equirect panorama projects to the same SH.
    h = 64
    dirs = equirect_directions(h, 2 * h)
    pano = np.stack([eval_radiance(c[:, k], dirs.reshape(-1, 3)).reshape(h, 2 * h) for k in range(3)], -1)
    np.testing.assert_allclose(project_equirect(pano.astype(np.float32)), cube_lighting(folder), atol=0.02)
    # ARKit's frame is GL's: +Y up is our +Z.
    np.testing.assert_allclose(GL_TO_WORLD @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])


def test_the_sh_light_node_takes_a_cube_map_folder(tmp_path):
    c = np.zeros((SH_COUNT, 3))
    c[0] = (2.0, 1.0, 0.5)
    c[2] = (1.0, 0.5, 0.25)                                          # brighter above
    folder = _write_faces(tmp_path / "probe", _faces_of(c))
    g = Graph()
    g.add_node("sh_light", "light", {"mode": "panorama", "panorama": str(folder), "window": False})
    out = Evaluator(g).evaluate([("light", "sh_rgb")])
    np.testing.assert_allclose(np.asarray(out[("light", "sh_rgb")]), c, atol=0.01)


def test_a_bad_cube_folder_is_named(tmp_path):
    folder = _write_faces(tmp_path / "probe", _faces_of(np.eye(SH_COUNT)[:, :3] + 1.0))
    (folder / "nz.exr").unlink()
    with pytest.raises(InputError, match="no cube-map face 'nz'"):
        face_files(folder)
    write_image(folder / "nz.exr", np.zeros((8, 12, 3), np.float32))
    with pytest.raises(InputError, match="nz.exr: a cube-map face must be square"):
        cube_lighting(folder)
    write_image(folder / "NZ.png", np.zeros((24, 24, 3), np.float32))
    with pytest.raises(InputError, match="'nz' given twice"):
        face_files(folder)
