"""Canonical layer names of SPEC section 3 and their names in EXR files.

In memory a layer is a float32 array ``(H, W, C)``.  Per-basis layers are
stored as one layer per SH basis ``<file name>_sh<i>``.  EXR channel names are
``<layer>.<channel>`` with channels ``R G B`` for colour, ``A`` for alpha and
``Y`` for single-channel data (SPEC section 4).
"""
from __future__ import annotations

from dataclasses import dataclass

from .sh import SH_COUNT


@dataclass(frozen=True)
class LayerDef:
    """One layer of paper Table 1: its EXR name, channel count and pass."""

    name: str          #: name in files and in node ports (ASCII, no dots)
    channels: int      #: 1 or 3
    per_basis: bool    #: one slice per SH basis i = 0..8
    render_pass: str   #: "BG", "FG" or "ALL"
    meaning: str


LAYERS: dict[str, LayerDef] = {d.name: d for d in [
    LayerDef("B", 3, False, "BG", "background (the photograph)"),
    LayerDef("A", 1, False, "FG", "foreground alpha"),
    LayerDef("C", 3, True, "FG", "foreground colour under basis lighting Y_i"),
    LayerDef("Rspec", 3, True, "FG", "specular floor reflection of the foreground"),
    LayerDef("Rglossy", 3, True, "FG", "glossy (GGX) floor reflection of the foreground"),
    LayerDef("SspecB", 1, True, "FG", "background radiance the foreground blocks from the specular floor"),
    LayerDef("SglossyB", 1, True, "FG", "same for the glossy floor"),
    LayerDef("Sdiffn", 1, True, "FG", "diffuse shadow numerator (occluded cosine-weighted basis)"),
    LayerDef("Sdiffd", 1, True, "FG", "diffuse shadow denominator (all directions)"),
    LayerDef("I", 3, False, "ALL", "ground-truth composite"),
    LayerDef("R", 3, False, "ALL", "ground-truth floor reflection of the foreground"),
    LayerDef("S", 1, False, "ALL", "ground-truth shadow"),
    LayerDef("M", 1, False, "ALL", "pre-training reflection mask (1 - GGX roughness)"),
]}


def basis_layer_name(layer: str, i: int) -> str:
    """File name of slice ``i`` (0..8) of a per-basis layer, e.g. ``C_sh3``."""
    if not 0 <= i < SH_COUNT:
        raise ValueError(f"SH basis index {i} is outside 0..{SH_COUNT - 1}")
    return f"{layer}_sh{i}"


def channel_names(layer: str, channels: int) -> list[str]:
    """Channel suffixes of a layer with ``channels`` channels.

    3 → ``R G B``; 4 → ``R G B A``; 1 → ``A`` for the alpha layer ``A``,
    otherwise ``Y``; any other count → ``c0 c1 ...`` (feature maps).
    """
    if channels == 3:
        return ["R", "G", "B"]
    if channels == 4:
        return ["R", "G", "B", "A"]
    if channels == 1:
        return ["A"] if layer == "A" else ["Y"]
    return [f"c{k}" for k in range(channels)]
