"""Evaluation at a proxy scale (nodes/evaluate.py ``Evaluator(proxy=...)``).

References: numpy block means for the area averaging, and the same graph
evaluated at full resolution on a photo downscaled by hand.
"""
import numpy as np
import pytest

from nodes.evaluate import Evaluator, OutputCache, proxy_picture
from nodes.graph import Graph
from renderer.image_io import write_image

import nodes.library.builtin  # noqa: F401  (registers the node types)


def test_proxy_picture_is_the_block_mean_with_edge_padding():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1.0, 2.0, (7, 9, 3)).astype(np.float32)
    out = proxy_picture(a, 2)
    padded = np.pad(a, ((0, 1), (0, 1), (0, 0)), mode="edge").astype(np.float64)
    expected = padded.reshape(4, 2, 5, 2, 3).mean(axis=(1, 3))
    assert out.shape == (4, 5, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out, expected, rtol=1e-6, atol=1e-6)
    const = np.ones((1, 1, 3), np.float32)
    assert proxy_picture(const, 2) is const and proxy_picture(a, 1) is a


@pytest.fixture
def photo_graph(tmp_path):
    rng = np.random.default_rng(1)
    photo = rng.uniform(0.0, 1.0, (40, 64, 3)).astype(np.float32)
    path = tmp_path / "photo.exr"
    write_image(path, photo)
    g = Graph(base_dir=str(tmp_path))
    g.add_node("load_image", "photo", {"path": "photo.exr"})
    g.add_node("blend", "blend", {"shadow_gain": 1.0})
    g.connect("photo", "image", "blend", "background")      # composite = B (no S, A, C, R)
    return g, photo


def test_a_proxy_evaluation_runs_the_graph_on_the_area_averaged_photo(photo_graph):
    g, photo = photo_graph
    cache = OutputCache()
    full = Evaluator(g, cache).value("blend", "composite")
    proxy_eval = Evaluator(g, cache, proxy=2)
    half = proxy_eval.value("blend", "composite")
    assert full.shape == (40, 64, 3) and half.shape == (20, 32, 3)
    # the photo came from the cache (read once) and was averaged 2 x 2
    run = proxy_eval.last_report.runs["photo"]
    assert any("proxy 1/2" in n for n in run.notes)
    blocks = photo.astype(np.float64).reshape(20, 2, 32, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(full, photo, atol=1e-6)
    np.testing.assert_allclose(half, blocks, atol=1e-6)
    assert Evaluator(g, cache, proxy=2).node_key("blend") != Evaluator(g, cache).node_key("blend")
    assert Evaluator(g, cache, proxy=2).node_key("blend") == proxy_eval.node_key("blend")


def test_bad_proxy_scales_are_refused(photo_graph):
    g, _ = photo_graph
    for bad in (0, 9, 1.5, True):
        with pytest.raises(ValueError, match="proxy"):
            Evaluator(g, proxy=bad)
