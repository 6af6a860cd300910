"""Slimming the full-resolution convolutions (nets/slim.py): what changes and
what must stay, checked against the 3x3 convolution it replaces."""
import pytest
import torch
import torch.nn.functional as F

from nets.layout import default_arch
from nets.models import UNet, build_nets
from nets.slim import pointwise_full_res, pointwise_weights


def _arch3():
    a = default_arch()
    for kind in ("shadow", "reflection"):
        a[kind]["full_res_kernel"] = 3
    return a


def test_summed_taps_equal_the_3x3_convolution_on_a_constant_image():
    torch.manual_seed(0)
    w = torch.randn(8, 5, 3, 3)
    x = torch.randn(1, 5, 1, 1).expand(1, 5, 12, 12)     # constant per channel
    full = F.conv2d(x, w, padding=1)
    point = F.conv2d(x, pointwise_weights(w))
    assert torch.allclose(full[..., 1:-1, 1:-1], point[..., 1:-1, 1:-1], atol=1e-5)


def test_slimming_changes_the_two_full_resolution_convolutions_only():
    torch.manual_seed(1)
    arch = _arch3()
    nets = build_nets(arch)
    state = nets.state_dict()
    new_arch, new_state = pointwise_full_res(arch, state)
    assert new_arch["shadow"]["full_res_kernel"] == 1 == new_arch["reflection"]["full_res_kernel"]
    assert arch["shadow"]["full_res_kernel"] == 3                     # the input is not modified
    changed = {k for k in state if state[k].shape != new_state[k].shape or not torch.equal(state[k], new_state[k])}
    top_s, top_r = len(arch["shadow"]["decoder"]) - 1, len(arch["reflection"]["decoder"]) - 1
    assert changed == {"shadow.unet.stem.weight", f"shadow.unet.up.{top_s}.weight",
                       "reflection.unet.stem.weight", f"reflection.unet.up.{top_r}.weight"}
    for k in changed:
        assert new_state[k].shape[2:] == (1, 1)
        assert torch.allclose(new_state[k], state[k].sum(dim=(2, 3), keepdim=True))
    slim = build_nets(new_arch)
    slim.load_state_dict(new_state)                                   # the weights fit the new architecture
    with pytest.raises(ValueError, match="already 1x1"):
        pointwise_full_res(new_arch, new_state)
    with pytest.raises(ValueError, match="only the shadow and reflection"):
        pointwise_full_res(arch, state, ("light",))


def test_old_architectures_without_the_key_build_3x3_convolutions():
    arch = _arch3()
    for kind in ("shadow", "reflection"):
        del arch[kind]["full_res_kernel"]
    nets = build_nets(arch)
    assert nets["shadow"].unet.stem.kernel_size == (3, 3)
    assert nets["reflection"].unet.up[-1].kernel_size == (3, 3)
    with pytest.raises(ValueError, match="1 or 3"):
        UNet(3, 1, [4, 8], [4], full_res_kernel=5)
