"""Metadata of the ONNX model files (SPEC §4), with the ``onnx`` package only.

Every shipped model carries string ``metadata_props``: ``neucomp_model``
(its network), ``input_layout`` (JSON: names, shapes, meaning of each input
and output), ``normalisation``, ``architecture`` (JSON), ``training_data``
(JSON summary of the dataset manifest), ``training`` (JSON: stages, seed,
optimiser), ``evaluation`` (JSON figures of ``neucomp eval``, or a note that
there are none yet) and ``parity_max_abs_error`` (torch against onnxruntime
at export).
"""
from __future__ import annotations

import json
import os
from typing import Mapping

from renderer.atomic import atomic_path
from renderer.errors import InputError


def read_metadata(path: str | os.PathLike) -> dict[str, str]:
    """The ``metadata_props`` of an ONNX file as a dict of strings."""
    import onnx
    try:
        model = onnx.load(os.fspath(path), load_external_data=False)
    except Exception as exc:
        raise InputError(f"{os.fspath(path)} is not a readable ONNX model ({exc})") from None
    return {p.key: p.value for p in model.metadata_props}


def update_metadata(path: str | os.PathLike, props: Mapping[str, object]) -> None:
    """Set (or replace) metadata entries of an ONNX file, atomically.

    Non-string values are stored as JSON.  The weights are not touched.
    """
    import onnx
    name = os.fspath(path)
    try:
        model = onnx.load(name)
    except Exception as exc:
        raise InputError(f"{name} is not a readable ONNX model ({exc})") from None
    values = {k: v if isinstance(v, str) else json.dumps(v, default=float) for k, v in props.items()}
    kept = [p for p in model.metadata_props if p.key not in values]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    for k, v in values.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    with atomic_path(name) as tmp:
        onnx.save(model, str(tmp))
