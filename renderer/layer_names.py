"""The two layer-name schemes of a layer stack (SPEC section 4, "Layer names").

In memory, in the graph and in datasets the layers carry the paper's SPEC
section 3 names (``B``, ``S``, ``R``, ``C``, ``A``, ``M``, ``C_sh3`` ...).  A
stack for users may store them under descriptive names
(:data:`DESCRIPTIVE_NAMES`: ``background``, ``shadow``, ``reflection``,
``colour``, ``matte``, ``reflection_mask``, ``colour_sh3`` ...), so that no
layer of a flat channel list reads as a colour channel (``B.R``, ``R.G``); the
header records which (:data:`LAYER_NAMES_KEY`), and a stack without the key
has the letters.  :mod:`renderer.layer_stack` writes and reads the files.
"""
from __future__ import annotations

import re
from typing import Any, Iterable, Mapping

import numpy as np

from .errors import InputError
from .sh import SH_COUNT

#: A per-basis slice's suffix, ``_sh0`` … ``_sh8``.
BASIS_SLICE = re.compile(rf"_sh[0-{SH_COUNT - 1}]$")

#: The layer-name schemes of a stack: ``descriptive`` (the SPEC section 3
#: layers stored under :data:`DESCRIPTIVE_NAMES`) and ``letters`` (the paper's
#: names as they are).
LAYER_NAME_SCHEMES = ("descriptive", "letters")
#: Metadata key recording the scheme (so also the attribute ``neucomp_layer_names``);
#: a stack without it has the letters.
LAYER_NAMES_KEY = "layer_names"
#: The scheme of a stack whose header does not say (every stack before the key).
DEFAULT_READ_SCHEME = "letters"
#: SPEC section 3 (paper) layer name -> its name in a ``descriptive`` stack.
#: A per-basis slice ``<letters>_sh<i>`` is ``<descriptive>_sh<i>``; layers
#: not listed (``composite``, ``mask_<object>``, ``id``, ...) keep their names.
DESCRIPTIVE_NAMES: dict[str, str] = {
    "B": "background", "S": "shadow", "R": "reflection", "C": "colour", "A": "matte",
    "M": "reflection_mask", "I": "ground_truth",
    "Rspec": "reflection_specular", "Rglossy": "reflection_glossy",
    "SspecB": "blocked_specular", "SglossyB": "blocked_glossy",
    "Sdiffn": "shadow_numerator", "Sdiffd": "shadow_denominator",
}
_LETTER_NAMES = {v: k for k, v in DESCRIPTIVE_NAMES.items()}
#: One-channel layers whose channel is ``A`` (alpha), not ``Y``: the alpha
#: layer under either scheme.
ALPHA_LAYERS = frozenset({"A", DESCRIPTIVE_NAMES["A"]})
#: Names a descriptive layer never has: channel letters and Nuke's built-in layers.
RESERVED_LAYER_NAMES = frozenset({"R", "G", "B", "A", "Y", "Z", "rgba", "rgb", "alpha", "depth", "motion",
                                  "forward", "backward", "mask", "deep"})


def check_layer_names(layer_names: str, where: str = "layer_names") -> str:
    """``layer_names`` if it is one of :data:`LAYER_NAME_SCHEMES`, else :class:`InputError` naming ``where``."""
    if layer_names not in LAYER_NAME_SCHEMES:
        raise InputError(f"{where}: unknown layer-name scheme {layer_names!r} "
                         f"(choose from {', '.join(LAYER_NAME_SCHEMES)})")
    return layer_names


def layer_name_scheme(metadata: Mapping[str, Any], path: str = "the stack") -> str:
    """The layer-name scheme a stack header records (``letters`` when it records none).

    Raises
    ------
    InputError
        The header's ``layer_names`` is not one of :data:`LAYER_NAME_SCHEMES`
        (the message names ``path``).
    """
    value = metadata.get(LAYER_NAMES_KEY, DEFAULT_READ_SCHEME)
    if value not in LAYER_NAME_SCHEMES:
        raise InputError(f"{path}: the header's {LAYER_NAMES_KEY} is {value!r}, not one of "
                         f"{', '.join(LAYER_NAME_SCHEMES)}")
    return value


def split_slice(name: str) -> tuple[str, str]:
    """``("C", "_sh3")`` for ``C_sh3``; ``(name, "")`` for a layer that is no per-basis slice."""
    m = BASIS_SLICE.search(name)
    return (name[:m.start()], m.group(0)) if m else (name, "")


def file_layer_name(spec_name: str, layer_names: str) -> str:
    """The name a layer with SPEC section 3 name ``spec_name`` is stored under in a
    stack of scheme ``layer_names`` (``file_layer_name("C_sh3", "descriptive")`` is
    ``"colour_sh3"``; any name under ``letters``, and names not in
    :data:`DESCRIPTIVE_NAMES`, as they are)."""
    if check_layer_names(layer_names) == "letters":
        return spec_name
    base, suffix = split_slice(spec_name)
    return DESCRIPTIVE_NAMES.get(base, base) + suffix


def spec_layer_name(name: str, layer_names: str) -> str:
    """The SPEC section 3 name of the layer a stack of scheme ``layer_names`` stores as
    ``name`` (the inverse of :func:`file_layer_name`)."""
    if check_layer_names(layer_names) == "letters":
        return name
    base, suffix = split_slice(name)
    return _LETTER_NAMES.get(base, base) + suffix


def rename_layers(name: str, layers: Mapping[str, np.ndarray], layer_names: str, default_layer: str | None,
                   half: Iterable[str] | bool):
    """``layers``, ``default_layer`` and ``half`` under ``layer_names``'s file names
    (:func:`write_layer_stack`)."""
    check_layer_names(layer_names, f"cannot write {name}: layer_names")
    if layer_names == "letters":
        return layers, default_layer, half
    renamed: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}
    for lname, arr in layers.items():
        new = file_layer_name(lname, layer_names) if isinstance(lname, str) else lname
        if new in source or (new != lname and new in layers):
            first, second = (source[new], lname) if new in source else (lname, new)
            raise InputError(f"cannot write {name}: layers {first!r} and {second!r} would both be stored as "
                             f"{new!r} under layer_names='descriptive'; rename one of them or use 'letters'")
        source[new] = lname
        renamed[new] = arr
    if default_layer is not None:
        default_layer = file_layer_name(default_layer, layer_names)
    if not isinstance(half, bool) and half is not None:
        half = [file_layer_name(h, layer_names) for h in ([half] if isinstance(half, str) else half)]
    return renamed, default_layer, half
