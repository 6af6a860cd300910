"""Real-panorama crops as light-net samples: the mirror rule against the
panorama's own geometry, the bank's lighting against crop_lighting, and a
light stage that mixes them into its batches."""
import json

import numpy as np
import pytest
import torch

from renderer import sh
from renderer.errors import InputError
from renderer.image_io import write_image
from renderer.panorama import crop_lighting, crop_lighting_unwindowed
from nets.real_crops import MIRROR_X_SIGNS, build_bank, crop_view, training_panoramas
from nets.pipeline import light_view
from nets.train import CHECKPOINT_NAME, LOG_NAME, TrainSettings, _with_real_crops, read_log, train

from test_nets_support import make_tiny_dataset

torch.set_num_threads(1)
H, W = 48, 96


def _panorama(seed=0):
    """A smooth random panorama (a few bright lobes) in Blender's equirect convention."""
    rng = np.random.default_rng(seed)
    d = sh.equirect_directions(H, W)
    out = np.full((H, W, 3), 0.2, np.float32)
    for _ in range(3):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        out += (rng.uniform(0.5, 3.0, 3) * np.exp(8.0 * (d @ axis - 1.0))[..., None]).astype(np.float32)
    return out


def _mirrored_x(pano):
    """The panorama of the world mirrored X → −X: azimuth φ → π − φ, i.e. column j → W/2 − 1 − j."""
    w = pano.shape[1]
    return pano[:, (w // 2 - 1 - np.arange(w)) % w]


def test_mirror_signs_are_the_reflection_of_the_basis():
    dirs = sh.fibonacci_sphere(300)
    mirrored = dirs * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(sh.sh_basis(mirrored), sh.sh_basis(dirs) * MIRROR_X_SIGNS, atol=1e-12)


def test_a_flipped_crop_is_the_photo_of_the_mirrored_world():
    # yaw 90°: the crop's world frame is the panorama's frame (photo_frame_rotation is the identity).
    pano = _panorama()
    mirror = _mirrored_x(pano)
    view = crop_view(pano, yaw_deg=90.0, pitch_deg=20.0, fov_y_deg=47.0, size=32)
    view_m = crop_view(mirror, yaw_deg=90.0, pitch_deg=20.0, fov_y_deg=47.0, size=32)
    np.testing.assert_allclose(view_m, view[:, ::-1], rtol=1e-5, atol=1e-6)
    # (Unwindowed: the window is found on a direction grid that is not mirror-symmetric.)
    np.testing.assert_allclose(crop_lighting_unwindowed(mirror, 90.0),
                               crop_lighting_unwindowed(pano, 90.0) * MIRROR_X_SIGNS, rtol=1e-6, atol=1e-9)


def test_bank_lighting_is_crop_lighting_and_draws_mirror_both(tmp_path):
    pano = _panorama(1)
    path = tmp_path / "p.exr"
    write_image(path, pano)
    bank = build_bank([str(path)], yaws=4, pitches=(15.0, 30.0), size=16)
    assert len(bank) == 8 and bank.views.shape == (8, 3, 16, 16) and bank.views.dtype == np.float32
    for k, yaw in enumerate((0.0, 90.0, 180.0, 270.0)):
        want = crop_lighting(pano, yaw)[0].astype(np.float32)
        np.testing.assert_array_equal(bank.sh[2 * k], want)
        np.testing.assert_array_equal(bank.sh[2 * k + 1], want)
        v = crop_view(pano, yaw_deg=yaw, pitch_deg=30.0, fov_y_deg=47.0, size=16)
        np.testing.assert_allclose(bank.views[2 * k + 1], np.moveaxis(v, -1, 0), atol=1e-4)
    views, coeffs = bank.draw(np.random.default_rng(0), 64)
    plain = [np.flatnonzero([np.array_equal(v, b) for b in bank.views]) for v in views]
    flipped = [np.flatnonzero([np.array_equal(v, b[..., ::-1]) for b in bank.views]) for v in views]
    n_plain = sum(len(p) > 0 for p in plain)
    assert 10 < n_plain < 54 and all(len(p) or len(f) for p, f in zip(plain, flipped))
    for v, c, p, f in zip(views, coeffs, plain, flipped):
        want = bank.sh[p[0]] if len(p) else bank.sh[f[0]] * MIRROR_X_SIGNS
        np.testing.assert_array_equal(c, want)
    with pytest.raises(InputError, match="no real equirectangular panorama"):
        build_bank([])


@pytest.mark.slow
def test_light_stage_with_real_crops(tmp_path):
    data = tmp_path / "data"
    make_tiny_dataset(data)
    pano_path = tmp_path / "pano.exr"
    write_image(pano_path, _panorama(2))
    manifest = json.loads((data / "manifest.json").read_text())
    settings = dict(data=str(data), stage="light", progress=False, max_steps=3, real_crops=2, log_every=1)
    with pytest.raises(InputError, match="no real equirectangular panorama"):
        train(TrainSettings(out=str(tmp_path / "r0"), **settings))
    manifest["sources"] = [{"name": "p", "kind": "equirect", "path": str(pano_path)},
                           {"name": "gone", "kind": "equirect", "path": str(tmp_path / "missing.exr")}]
    (data / "manifest.json").write_text(json.dumps(manifest))
    assert training_panoramas(manifest) == [str(pano_path)]
    run = tmp_path / "r1"
    train(TrainSettings(out=str(run), **settings))
    assert (run / CHECKPOINT_NAME).exists()
    rows = [r for r in read_log(run / LOG_NAME) if r["train_loss"]]
    assert len(rows) == 3 and all(np.isfinite(float(r["train_loss"])) for r in rows)
    with pytest.raises(InputError, match="--real-crops must be 0 or more"):
        train(TrainSettings(out=str(run), **{**settings, "real_crops": -1}))


def test_real_crops_are_appended_to_the_light_view_of_the_batch(tmp_path):
    path = tmp_path / "p.exr"
    write_image(path, _panorama(3))
    bank = build_bank([str(path)], yaws=3, pitches=(20.0,), size=128)
    b = torch.rand(4, 3, 32, 32)
    c = torch.rand(4, 9)
    s = TrainSettings(data="", stage="light", out="", real_crops=2)
    out = _with_real_crops({"B": b, "sh": c}, bank, 128, s, np.random.default_rng(5))
    views, coeffs = bank.draw(np.random.default_rng(5), 2)
    assert out["B"].shape == (6, 3, 128, 128) and out["sh"].shape == (6, 9)
    assert torch.equal(out["B"][:4], light_view(b, 128)) and torch.equal(out["sh"][:4], c)
    assert np.array_equal(out["B"][4:].numpy(), views) and np.array_equal(out["sh"][4:].numpy(), coeffs)
