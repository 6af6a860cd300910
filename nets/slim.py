"""Turning a trained U-Net's full-resolution 3×3 convolutions into 1×1 ones.

The stem and the last decoder convolution of the shadow and reflection
U-Nets run at full network resolution and cost about half of each net's
time on this CPU (``neucomp bench nets``).  :func:`pointwise_full_res`
replaces each by a 1×1 convolution whose weights are the sum of the 3×3
taps: on a locally constant input the two give the same output, so the
slimmed network starts close to the trained one and is fine-tuned from
there (run r9 of ``training/recipes/shipped.json``).
"""
from __future__ import annotations

import copy

import torch

from .models import build_nets

#: The networks whose U-Nets are slimmed by default.
SLIM_NETS = ("shadow", "reflection")


def pointwise_weights(weight: torch.Tensor) -> torch.Tensor:
    """(out, in, k, k) convolution weights → (out, in, 1, 1): the sum over the taps."""
    return weight.sum(dim=(2, 3), keepdim=True)


def pointwise_full_res(arch: dict, state: dict, nets: tuple[str, ...] = SLIM_NETS) -> tuple[dict, dict]:
    """The architecture and weights of ``nets`` with 1×1 full-resolution convolutions.

    Parameters
    ----------
    arch : dict
        An architecture dict (``nets.layout.DEFAULT_ARCH``'s keys) whose
        ``nets`` have ``full_res_kernel`` 3 (or no such key).
    state : dict
        The ``state_dict`` of ``build_nets(arch)``.
    nets : tuple of str
        Which of ``shadow`` and ``reflection`` to slim.

    Returns
    -------
    (arch, state): new dicts; every other weight is copied unchanged.
    """
    arch = copy.deepcopy(arch)
    for kind in nets:
        if kind not in SLIM_NETS:
            raise ValueError(f"only the {' and '.join(SLIM_NETS)} nets can be slimmed, not {kind!r}")
        if arch[kind].get("full_res_kernel", 3) != 3:
            raise ValueError(f"the {kind} net's full-resolution convolutions are already 1x1")
        arch[kind]["full_res_kernel"] = 1
    slim = build_nets(arch)
    # UNet.up runs from the deepest level up: its last convolution is the full-resolution one.
    full_res = {name for kind in nets
                for name in (f"{kind}.unet.stem.weight", f"{kind}.unet.up.{len(arch[kind]['decoder']) - 1}.weight")}
    new_state = {}
    for name, value in slim.state_dict().items():
        old = state[name]
        new_state[name] = pointwise_weights(old) if name in full_res else old.clone()
        if new_state[name].shape != value.shape:
            raise ValueError(f"weight {name}: {tuple(old.shape)} does not fit {tuple(value.shape)}")
    slim.load_state_dict(new_state)
    return arch, slim.state_dict()


def slim_checkpoint(src, dst, nets: tuple[str, ...] = SLIM_NETS) -> dict:
    """Write ``dst`` (a checkpoint file): the checkpoint ``src`` with :func:`pointwise_full_res`
    applied, as a finished run (no stage in progress) that ``neucomp train`` continues.
    Returns the new architecture dict."""
    from pathlib import Path
    from .train import _save_checkpoint, load_checkpoint
    ckpt = load_checkpoint(Path(src))
    arch, state = pointwise_full_res(ckpt["arch"], ckpt["nets"], nets)
    _save_checkpoint(Path(dst), {**ckpt, "arch": arch, "nets": state, "plan_name": "slim",
                                 "done": [], "current": None})
    return arch
