"""The networks, the network inputs, the differentiable pipeline and the
Laplacian loss: shapes at any size, properties that must hold, gradient flow
from the composite to every parameter, and the loss on inputs whose value
is known analytically."""
import numpy as np
import pytest
import torch

from renderer.compositing import raw_diffuse_shadow
from nets.layout import FEATURE_CHANNELS, network_size
from nets.losses import coefficient_l1, laplacian_l1, laplacian_pyramid, pyramid_levels
from nets.models import build_nets
from nets.net_inputs import reflection_inputs, shadow_inputs
from nets.pipeline import light_view, predict

from test_nets_support import make_scene

# Tiny tensors: one thread is as fast as two, and does not stall on a shared, busy CPU.
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    return build_nets()


def _batch(n=2, size=32, seed=0):
    rng = np.random.default_rng(seed)
    scenes = [make_scene(rng, size, size) for _ in range(n)]
    out = {}
    for name in ("B", "A", "I", "R", "S", "M"):
        out[name] = np.stack([np.moveaxis(s["layers"][name], -1, 0) for s in scenes])
    for name in ("C", "Rspec", "Rglossy", "SspecB", "SglossyB", "Sdiffn", "Sdiffd"):
        out[name] = np.stack([np.stack([np.moveaxis(s["layers"][f"{name}_sh{i}"], -1, 0) for i in range(9)])
                              for s in scenes])
    out["sh"] = np.stack([s["sh"] for s in scenes])
    return {k: torch.from_numpy(np.asarray(v, np.float32)) for k, v in out.items()}


def test_network_size_of_a_720p_photo():
    assert network_size(1280, 720) == (228, 128)
    assert network_size(720, 1280) == (128, 228)
    assert network_size(500, 500) == (128, 128)


@pytest.mark.parametrize("h,w", [(128, 228), (128, 128), (77, 100)])
def test_fully_convolutional_nets_take_any_size(nets, h, w):
    b = torch.rand(1, 3, h, w)
    with torch.no_grad():
        m, f = nets["roughness"](b)
        s = nets["shadow"](b, torch.rand(1, 9, h, w) * 0.1)
        r = nets["reflection"](f, torch.randn(1, 3, h, w), torch.randn(1, 3, h, w))
    assert m.shape == (1, 1, h, w) and f.shape == (1, FEATURE_CHANNELS, h, w)
    assert s.shape == (1, 1, h, w) and r.shape == (1, 3, h, w)
    assert torch.all((m >= 0) & (m <= 1))


def test_light_net_shape_and_exposure_scaling(nets):
    b = torch.rand(3, 3, 128, 128) + 0.05
    with torch.no_grad():
        c = nets["light"](b)
        c2 = nets["light"](2.5 * b)
    assert c.shape == (3, 9)
    # Lighting is linear in the photo's exposure: the estimate must be too.
    assert torch.allclose(c2, 2.5 * c, rtol=1e-4, atol=1e-5)


def test_reflection_net_is_linear_in_the_lighting_scale(nets):
    f = torch.randn(1, FEATURE_CHANNELS, 32, 48)
    g, s = torch.randn(1, 3, 32, 48), torch.randn(1, 3, 32, 48)
    with torch.no_grad():
        r1, r3 = nets["reflection"](f, g, s), nets["reflection"](f, 3 * g, 3 * s)
    assert torch.allclose(r3, 3 * r1, rtol=1e-4, atol=1e-5)


def test_light_view_takes_the_centre_square():
    b = torch.zeros(1, 3, 128, 228)
    b[:, :, :, 50:178] = 1.0  # exactly the centre 128 columns
    assert torch.equal(light_view(b), torch.ones(1, 3, 128, 128))
    big = torch.arange(256.0).repeat(256, 1)[None, None].repeat(1, 3, 1, 1)
    # 256 → 128 by area averaging: each output column is the mean of two input columns.
    assert torch.allclose(light_view(big)[0, 0, 0, :3], torch.tensor([0.5, 2.5, 4.5]))


def test_shadow_inputs_split_the_raw_shadow():
    batch = _batch()
    shin = shadow_inputs(batch["Sdiffn"].numpy(), batch["Sdiffd"].numpy(), batch["sh"].numpy())
    assert shin.shape == (2, 9, 32, 32) and shin.dtype == np.float32
    for k in range(2):
        c = batch["sh"][k].numpy()
        num, den = batch["Sdiffn"][k].numpy(), batch["Sdiffd"][k].numpy()
        # Channel i by its definition, pixel by pixel.
        d = sum(c[j] * den[j, 0] for j in range(9))
        for i in (0, 2, 6):
            assert np.allclose(shin[k, i], c[i] * num[i, 0] / d, rtol=1e-5, atol=1e-7)
        assert np.allclose(shin[k].sum(0), raw_diffuse_shadow(num, den, c)[0], rtol=1e-5, atol=1e-6)


def test_shadow_inputs_are_zero_where_the_floor_gets_no_light():
    den = np.zeros((1, 9, 1, 2, 2), np.float32)
    num = np.ones((1, 9, 1, 2, 2), np.float32)
    assert np.all(shadow_inputs(num, den, np.ones((1, 9), np.float32)) == 0)


def test_reflection_inputs_are_relit_reflection_minus_blocked_background():
    batch = {k: v.numpy() for k, v in _batch().items()}
    g, s = reflection_inputs(batch["Rglossy"], batch["SglossyB"], batch["Rspec"], batch["SspecB"], batch["sh"])
    c = batch["sh"][1]
    want_g = sum(c[i] * (batch["Rglossy"][1, i] - batch["SglossyB"][1, i]) for i in range(9))
    want_s = sum(c[i] * (batch["Rspec"][1, i] - batch["SspecB"][1, i]) for i in range(9))
    assert np.allclose(g[1], want_g, atol=1e-6) and np.allclose(s[1], want_s, atol=1e-6)


def test_shadow_net_with_a_zero_head_gives_the_raw_shadow():
    torch.manual_seed(1)
    net = build_nets()["shadow"]
    with torch.no_grad():
        net.unet.head.weight.zero_()
        net.unet.head.bias.zero_()
    batch = _batch()
    with torch.no_grad():
        s = net(batch["B"], shadow_inputs(batch["Sdiffn"], batch["Sdiffd"], batch["sh"]))
    for k in range(2):
        raw = raw_diffuse_shadow(batch["Sdiffn"][k].numpy(), batch["Sdiffd"][k].numpy(), batch["sh"][k].numpy())
        assert np.allclose(s[k].numpy(), raw, atol=1e-5)


def test_predict_with_true_layers_reproduces_the_ground_truth(nets):
    batch = _batch()
    with torch.no_grad():
        out = predict(nets, batch, light="gt", shadow="gt", reflection="gt")
    # Eq. 1 with the true S and R and the true lighting is how the tiny dataset made I.
    assert torch.allclose(out["I"], batch["I"], atol=2e-3)


def test_raw_choices_match_their_definitions(nets):
    batch = _batch()
    with torch.no_grad():
        out = predict(nets, batch, light="gt", shadow="raw", reflection="spec")
    c = batch["sh"][0].numpy()
    raw = raw_diffuse_shadow(batch["Sdiffn"][0].numpy(), batch["Sdiffd"][0].numpy(), c)
    spec = sum(c[i] * batch["Rspec"][0, i].numpy() for i in range(9))
    assert np.allclose(out["S"][0].numpy(), raw, atol=1e-5)
    assert np.allclose(out["R"][0].numpy(), spec, atol=1e-5)


def test_gradients_reach_every_parameter_through_relight_and_blend():
    torch.manual_seed(2)
    nets = build_nets()
    batch = _batch()
    out = predict(nets, batch, light="net", shadow="net", reflection="net")
    loss = laplacian_l1(out["I"], batch["I"])
    loss.backward()
    for name, p in nets.named_parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) > 0, f"no gradient reaches {name}"
    # And the lighting itself: the composite is differentiable in c (Eq. 10–12).
    c = batch["sh"].clone().requires_grad_(True)
    out = predict(nets, {**batch, "sh": c}, light="gt", shadow="raw", reflection="spec")
    out["I"].sum().backward()
    assert c.grad is not None and torch.all(torch.isfinite(c.grad)) and torch.count_nonzero(c.grad) > 0


def test_laplacian_loss_is_zero_for_equal_images():
    x = torch.rand(2, 3, 64, 48)
    assert laplacian_l1(x, x.clone()).item() == 0.0


@pytest.mark.parametrize("h,w", [(32, 32), (128, 128), (37, 50)])
def test_laplacian_loss_of_a_constant_offset_is_the_offset(h, w):
    x = torch.rand(2, 3, h, w)
    # Only the low-pass residual sees a constant: the loss is exactly |δ|.
    assert laplacian_l1(x + 0.25, x).item() == pytest.approx(0.25, rel=1e-5)
    assert laplacian_l1(x, x - 0.1).item() == pytest.approx(0.1, rel=1e-5)


def test_laplacian_loss_of_a_checkerboard_is_its_amplitude():
    y, x = np.mgrid[0:64, 0:64]
    board = torch.from_numpy(0.3 * (-1.0) ** (x + y)).float()[None, None].repeat(1, 3, 1, 1)
    base = torch.rand(1, 3, 64, 64)
    # The binomial kernel removes the Nyquist frequency: only level 0 sees it.
    assert laplacian_l1(base + board, base).item() == pytest.approx(0.3, rel=1e-5)
    assert laplacian_l1(base + board + 0.2, base).item() == pytest.approx(0.5, rel=1e-5)


def test_laplacian_pyramid_reconstructs_the_image():
    x = torch.rand(1, 2, 45, 61)
    levels = laplacian_pyramid(x)
    assert len(levels) == pyramid_levels(45, 61) == 4
    rec = levels[-1]
    for band in reversed(levels[:-1]):
        rec = band + torch.nn.functional.interpolate(rec, size=band.shape[-2:], mode="bilinear", align_corners=False)
    assert torch.allclose(rec, x, atol=1e-6)


def test_pyramid_levels_stop_at_small_images():
    assert pyramid_levels(128, 128) == 5
    assert pyramid_levels(32, 32) == 4
    assert pyramid_levels(3, 3) == 1


def test_coefficient_l1():
    a = torch.zeros(2, 9)
    b = torch.full((2, 9), 0.5)
    b[1, 0] = 2.0
    assert coefficient_l1(a, b).item() == pytest.approx((17 * 0.5 + 2.0) / 18)


def test_an_untrained_shadow_net_is_close_to_the_raw_shadow():
    # The small head initialisation: before any training the correction is a
    # small fraction of the raw shadow's range, not the noise of a random head.
    torch.manual_seed(3)
    net = build_nets()["shadow"]
    batch = _batch()
    with torch.no_grad():
        s = net(batch["B"], shadow_inputs(batch["Sdiffn"], batch["Sdiffd"], batch["sh"]))
        raw = torch.stack([torch.from_numpy(raw_diffuse_shadow(batch["Sdiffn"][k].numpy(), batch["Sdiffd"][k].numpy(),
                                                               batch["sh"][k].numpy())) for k in range(2)])
    assert float((s - raw).abs().max()) < 0.02
    assert float((s - raw).abs().max()) > 0.0


def test_the_mask_head_ignores_the_scale_and_offset_of_the_features():
    # The reflection stage leaves F at any scale; the mask must stay out of
    # sigmoid saturation whatever it is (GroupNorm over each sample).
    torch.manual_seed(4)
    rough = build_nets()["roughness"]
    f = torch.randn(2, 8, 20, 24)
    with torch.no_grad():
        m = rough.mask(f)
        m_scaled = rough.mask(20.0 * f + 15.0)
    assert torch.allclose(m, m_scaled, atol=1e-4)
    assert 0.2 < float(m.mean()) < 0.6
