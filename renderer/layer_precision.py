"""Which layers of a stack are stored as 16-bit half floats (``precision``).

:func:`renderer.layer_stack.write_layer_stack` asks :func:`precision_layers`
(a ``precision`` of :data:`PRECISIONS`) or, for callers that name the half
layers themselves, :func:`half_layers`.
"""
from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np

from .errors import InputError
from .image_io import HALF_MAX
from .layer_names import BASIS_SLICE

#: What ``precision`` may say (:func:`write_layer_stack`): ``auto``: each layer
#: half when its values fit the half range, else float; ``half``: every layer
#: half (refused over the range); ``float``: every layer float;
#: ``half_basis``: the per-basis slices half, the rest float.
PRECISIONS = ("auto", "half", "float", "half_basis")
#: Metadata key recording the ``precision`` a stack was written with.
PRECISION_KEY = "precision"
#: Layers of exact whole numbers (the objects' ``id`` layer): 32-bit float in
#: every precision, since half holds whole numbers exactly only up to 2048.
EXACT_LAYERS = frozenset({"id"})
#: Largest whole number up to which every whole number is exact in half.
HALF_EXACT_INTEGER = 2048.0


def half_layers(name: str, half: Iterable[str] | bool, layers: Mapping[str, np.ndarray]) -> set[str]:
    if half is True:
        return {lname for lname in layers if BASIS_SLICE.search(lname)}
    if half is False or half is None:
        return set()
    chosen = {half} if isinstance(half, str) else set(half)
    unknown = sorted(chosen - set(layers))
    if unknown:
        raise InputError(f"cannot write {name}: half-float layers {', '.join(map(repr, unknown))} "
                         f"are not among the layers")
    return chosen


def precision_layers(name: str, precision: str, half: Iterable[str] | bool,
                      layers: Mapping[str, np.ndarray]) -> set[str]:
    """The layers stored as half under ``precision`` (:data:`PRECISIONS`)."""
    if precision not in PRECISIONS:
        raise InputError(f"cannot write {name}: unknown precision {precision!r} (choose from {', '.join(PRECISIONS)})")
    if half is True or (half not in (False, None) and (isinstance(half, str) or list(half))):
        raise InputError(f"cannot write {name}: give either half or precision, not both")
    if precision == "float":
        return set()
    if precision == "half_basis":
        return half_layers(name, True, layers)
    chosen = set()
    for lname, arr in layers.items():
        if lname in EXACT_LAYERS:
            continue
        peak = float(np.abs(arr).max())
        if precision == "half":
            chosen.add(lname)        # over the range: refused by the writer, naming the layer
        elif peak <= HALF_MAX and not (peak > HALF_EXACT_INTEGER and np.array_equal(arr, np.round(arr))):
            chosen.add(lname)
    return chosen
