"""A tiny dataset for the network tests, written by the tests themselves in
the SPEC §4 format (one multi-layer EXR per scene, a manifest with a split),
random but physically consistent: the floor's unoccluded diffuse
denominator is SPEC §1's ``d_i``, the numerator is ``d_i`` times an
occlusion blob, and ``I = B(1 − S)(1 − A) + C·A + R`` holds exactly."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from renderer.layer_stack import read_layer_stack, split_basis, write_layer_stack
from renderer.sh import FLOOR_DENOMINATOR

SIZE = 32


def _blob(rng, h, w, radius):
    cy, cx = rng.uniform(0.3, 0.7) * h, rng.uniform(0.3, 0.7) * w
    y, x = np.mgrid[0:h, 0:w]
    return np.exp(-((y - cy) ** 2 + (x - cx) ** 2) / (2 * radius ** 2))


def make_scene(rng: np.random.Generator, h: int = SIZE, w: int = SIZE) -> dict:
    """Layers (H, W, C) float32 of one scene and its lighting ``sh`` (9,)."""
    c = np.concatenate([[rng.uniform(2.0, 4.0)], rng.normal(0.0, 0.4, 8)])
    c[2] = abs(c[2]) + 0.5  # light from above
    d = FLOOR_DENOMINATOR
    den = np.broadcast_to(d[:, None, None, None], (9, h, w, 1)) * (1 + 0.05 * rng.uniform(-1, 1, (9, 1, 1, 1)))
    occl = np.clip(_blob(rng, h, w, rng.uniform(3, 7)) * rng.uniform(0.5, 0.9), 0, 1)
    num = den * occl[None, :, :, None] * (1 + 0.3 * rng.uniform(-1, 1, (9, 1, 1, 1)))
    light = float(d @ c)
    texture = 0.3 + 0.2 * rng.uniform(0, 1, (1, 1, 3)) + 0.1 * np.sin(np.arange(w) / rng.uniform(2, 5))[None, :, None]
    b = np.broadcast_to(texture * light * 0.4, (h, w, 3)).copy()
    alpha = (_blob(rng, h, w, 4.0) > 0.5).astype(np.float64)[..., None]
    colour_basis = rng.uniform(-0.1, 0.3, (9, 1, 1, 3)) * np.ones((9, h, w, 3))
    colour_basis[0] = np.abs(colour_basis[0]) + 0.3
    refl_shape = _blob(rng, h, w, 3.0)[None, :, :, None]
    rspec = rng.uniform(0.0, 0.2, (9, 1, 1, 3)) * refl_shape
    rglossy = 0.7 * rspec + 0.02 * rng.uniform(0, 1, (9, 1, 1, 3)) * _blob(rng, h, w, 6.0)[None, :, :, None]
    sspecb = 0.1 * refl_shape.repeat(9, 0) * rng.uniform(0, 0.2, (9, 1, 1, 1))
    sglossyb = 0.8 * sspecb
    m = rng.uniform(0.2, 0.9)
    relit = lambda x: np.tensordot(c, x, axes=1)  # noqa: E731  (Σ c_i X^i, independent of renderer.compositing)
    raw = relit(num) / relit(den)
    s = np.clip(raw + 0.1 * _blob(rng, h, w, 5.0)[..., None], 0, 1)
    r = m * (relit(rglossy) - 0.5 * relit(sglossyb))
    colour = relit(colour_basis)
    i = b * (1 - s) * (1 - alpha) + colour * alpha + r
    layers = {"B": b, "A": alpha, "I": i, "R": r, "S": s, "M": np.full((h, w, 1), m)}
    for name, arr in (("C", colour_basis), ("Rspec", rspec), ("Rglossy", rglossy), ("SspecB", sspecb),
                      ("SglossyB", sglossyb), ("Sdiffn", num), ("Sdiffd", den)):
        layers.update(split_basis(name, arr))
    return {"layers": {k: np.asarray(v, np.float32) for k, v in layers.items()}, "sh": c}


def make_tiny_dataset(folder: Path, count: int = 8, seed: int = 0, split=(6, 1, 1), size: int = SIZE) -> list[dict]:
    """Write ``count`` scenes and a manifest to ``folder``; returns the scenes."""
    rng = np.random.default_rng(seed)
    (folder / "scenes").mkdir(parents=True, exist_ok=True)
    scenes, names = [], []
    for k in range(count):
        sc = make_scene(rng, size, size)
        name = f"scenes/{k:06d}.exr"
        # The per-basis layers as half floats, as datasets may store them: keep the
        # written values so the tests compare against what the file holds.
        write_layer_stack(folder / name, sc["layers"], {"scene_index": k, "sh": sc["sh"].tolist(),
                                                        "lighting": {"sh": sc["sh"].tolist()}},
                          half=True, default_layer="I")
        sc["layers"] = read_layer_stack(folder / name).layers
        scenes.append(sc)
        names.append(name)
    a, b, _ = split
    which = ["train"] * a + ["val"] * b + ["test"] * (count - a - b)
    # The manifest keys of datagen.dataset (format, scenes with index/file/split, complete).
    manifest = {"format": "neucomp-dataset", "generator": "tests", "generator_version": "tests",
                "settings": {"count": count, "res": size, "seed": seed}, "sources": [], "holdout_sources": [],
                "split_counts": {n: which.count(n) for n in ("train", "val", "test")},
                "scenes": [{"index": k, "file": n, "split": w} for k, (n, w) in enumerate(zip(names, which))],
                "complete": True}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return scenes


def test_tiny_scene_obeys_eq1():
    sc = make_scene(np.random.default_rng(3))
    L = sc["layers"]
    colour = sum(sc["sh"][i] * L[f"C_sh{i}"] for i in range(9))
    expect = L["B"] * (1 - L["S"]) * (1 - L["A"]) + colour * L["A"] + L["R"]
    assert np.allclose(L["I"], expect, atol=1e-5)
    den = sum(sc["sh"][i] * L[f"Sdiffd_sh{i}"] for i in range(9))
    assert np.all(den > 0)
