"""Layer stacks: multi-layer OpenEXR files as SPEC section 4 names them.

A layer ``L`` with C channels is stored as the EXR channels ``L.<suffix>``
with the suffixes of :func:`renderer.layers.channel_names` (``R G B``,
``R G B A``, ``Y``, ``A`` for the alpha layer ``A``, ``c0 c1 ...``), so Nuke,
Blender and OpenImageIO list every layer by name.  Per-basis layers are one
layer per SH basis, ``<layer>_sh<i>``.  The header holds the caller's
metadata as JSON.  Files are single-part scanline images.  Each layer is
stored as 16-bit half or 32-bit float (``precision``: :data:`PRECISIONS`).

Layer names (``layer_names``: :data:`LAYER_NAME_SCHEMES`): in memory, in the
graph and in datasets the layers carry the paper's SPEC section 3 names
(``B``, ``S``, ``R``, ``C``, ``A``, ``M``, ``C_sh3`` ...).  A stack for users
may store them under descriptive names (:data:`DESCRIPTIVE_NAMES`:
``background``, ``shadow``, ``reflection``, ``colour``, ``matte``,
``reflection_mask``, ``colour_sh3`` ...), so that no layer of a flat channel
list reads as a colour channel (``B.R``, ``R.G``); the header records which
(:data:`LAYER_NAMES_KEY`), and a stack without the key has the letters.
The schemes are :mod:`renderer.layer_names`, the choice of half layers
:mod:`renderer.layer_precision` (their names are importable from here too).
"""
from __future__ import annotations

import io
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import OpenEXR

from .atomic import atomic_write_bytes
from .errors import InputError
from .user_files import read_user_bytes
from .image_io import (DEFAULT_MAX_PIXELS, HALF_MAX, REC709_CHROMATICITIES, check_output_path, exr_header,
                       read_exr_channels)
from .layer_names import (ALPHA_LAYERS, BASIS_SLICE, DEFAULT_READ_SCHEME, DESCRIPTIVE_NAMES,  # noqa: F401
                          LAYER_NAME_SCHEMES, LAYER_NAMES_KEY, RESERVED_LAYER_NAMES, check_layer_names,
                          file_layer_name, layer_name_scheme, rename_layers, spec_layer_name, split_slice)
from .layer_precision import (EXACT_LAYERS, HALF_EXACT_INTEGER, PRECISION_KEY, PRECISIONS,  # noqa: F401
                              half_layers, precision_layers)
from .layers import basis_layer_name, channel_names
from .sh import SH_COUNT

#: Header attribute holding the whole metadata dict as JSON.
METADATA_ATTRIBUTE = "neucomp_metadata"
#: Prefix of the per-key string attributes (``neucomp_<key>``).
KEY_ATTRIBUTE_PREFIX = "neucomp_"
#: Header attribute naming the layer also stored as the unprefixed channels.
DEFAULT_LAYER_ATTRIBUTE = "neucomp_default_layer"
#: Metadata keys that would collide with the attributes above.
RESERVED_KEYS = frozenset({"metadata", "default_layer"})
#: Name under which unprefixed channels of a file are returned.
UNPREFIXED_LAYER = "rgba"

COMPRESSIONS = {
    "none": OpenEXR.NO_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION, "zips": OpenEXR.ZIPS_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION, "piz": OpenEXR.PIZ_COMPRESSION, "pxr24": OpenEXR.PXR24_COMPRESSION,
    "b44": OpenEXR.B44_COMPRESSION, "b44a": OpenEXR.B44A_COMPRESSION, "dwaa": OpenEXR.DWAA_COMPRESSION,
    "dwab": OpenEXR.DWAB_COMPRESSION,
}
_LAYER_NAME = re.compile(r"[!-~]+")  # printable ASCII, no spaces
_CHANNEL_RANK = {"R": 0, "G": 1, "B": 2, "Y": 3, "A": 4}



@dataclass
class LayerStack:
    """The layers of a stack file.

    Attributes
    ----------
    path : str
        The file it was read from.
    layers : dict of str to np.ndarray
        Each layer as (H, W, C) float32 (C = 1 kept as (H, W, 1)), all of the
        same H, W; half channels are widened.  Unprefixed channels of the
        file appear as the layer ``"rgba"`` unless they repeat the default
        layer that a Neucomp writer recorded.
    metadata : dict
        The metadata given to :func:`write_layer_stack` (numpy values come
        back as lists and numbers); empty for files from other programs.
    channels : dict of str to list of str
        Each layer's EXR channel suffixes in the order of its last axis.
    default_layer : str or None
        The layer a viewer shows first (the unprefixed channels), if any.
    layer_names : str
        The file's layer-name scheme (:data:`LAYER_NAME_SCHEMES`), from its
        header's ``layer_names``; ``letters`` when the header does not say.
        :meth:`spec_layer` and :meth:`spec_layers` look layers up by their
        SPEC section 3 names under either scheme.
    """

    path: str
    layers: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, list[str]] = field(default_factory=dict)
    default_layer: str | None = None
    layer_names: str = DEFAULT_READ_SCHEME

    def name_for(self, spec_name: str) -> str:
        """The file's name of the SPEC section 3 layer ``spec_name`` (``"B"`` is
        ``"background"`` in a descriptive stack, ``"B"`` in a letters one)."""
        return file_layer_name(spec_name, self.layer_names)

    def spec_layer(self, spec_name: str) -> np.ndarray:
        """The layer with SPEC section 3 name ``spec_name`` (``B``, ``C_sh3``, ``mask_cup``)
        under the file's scheme, as (H, W, C) float32.

        Raises
        ------
        InputError
            The stack has no such layer (the message names the file, both names
            and the scheme).
        """
        name = self.name_for(spec_name)
        if name not in self.layers:
            also = f" ({spec_name!r} in SPEC names)" if name != spec_name else ""
            raise InputError(f"{self.path} has no layer {name!r}{also}; its layer names are "
                             f"{self.layer_names} (layers: {_list_names(self.layers)})")
        return self.layers[name]

    def spec_layers(self) -> dict[str, np.ndarray]:
        """Every layer under its SPEC section 3 name (the names nodes and datasets
        use): a descriptive stack's names turned back into letters, the others
        as they are."""
        return {spec_layer_name(name, self.layer_names): arr for name, arr in self.layers.items()}

    def channel_names(self, layer: str) -> list[str]:
        """EXR channel suffixes of ``layer`` in array order (e.g. ``['R', 'G', 'B']``)."""
        self.layer(layer)
        return list(self.channels[layer])

    def layer(self, name: str) -> np.ndarray:
        """Layer ``name`` as (H, W, C) float32.

        Raises
        ------
        InputError
            The stack has no such layer (the message names the file).
        """
        if name not in self.layers:
            raise InputError(f"{self.path} has no layer {name!r} (layers: {_list_names(self.layers)})")
        return self.layers[name]


def write_layer_stack(path: str | os.PathLike, layers: Mapping[str, np.ndarray],
                      metadata: Mapping[str, Any] | None = None, *, default_layer: str | None = None,
                      half: Iterable[str] | bool = (), precision: str | None = None,
                      compression: str = "zip", layer_names: str | None = None) -> None:
    """Write layers to one multi-layer OpenEXR file, atomically.

    Parameters
    ----------
    path : str or PathLike
        Destination ``.exr``; its folder must exist.
    layers : mapping of str to np.ndarray
        Layer name (printable ASCII, no dots or spaces) to an (H, W) or
        (H, W, C) float array; all layers share H, W.  Channel ``k`` of layer
        ``L`` becomes the EXR channel ``L.<channel_names(L, C)[k]>``.
    metadata : mapping, optional
        JSON-serialisable values (numpy arrays and scalars are converted to
        lists and numbers).  Stored as the string attribute
        ``neucomp_metadata`` (the whole dict as JSON) and, for each top-level
        key, ``neucomp_<key>`` (the value itself if it is a string, else its
        JSON), so ``exrheader`` shows them.  The keys ``metadata`` and
        ``default_layer`` are reserved.
    default_layer : str, optional
        A 3- or 4-channel layer that is also written as the unprefixed
        ``R G B (A)`` channels, which viewers show first; its name is stored
        in the attribute ``neucomp_default_layer``.
    half : iterable of str, or bool
        Layers stored as 16-bit half floats: the layers named, or with True
        every per-basis slice (every layer whose name ends in ``_sh0`` ..
        ``_sh8``); False or empty: none.  The rest are 32-bit float.  The
        unprefixed copy of the default layer has the default layer's type.
        Only without ``precision``.
    precision : str, optional
        One of :data:`PRECISIONS`, instead of ``half``: ``auto`` stores a
        layer as half when every value is within the half range
        (``|v| <= 65504``) and it is not an exact layer (the ``id`` layer,
        :data:`EXACT_LAYERS`, or a layer of whole numbers over 2048), else
        as float; ``half`` stores every layer but the exact ones as half;
        ``float`` stores every layer as float; ``half_basis`` is ``half=True``.
        It is recorded in the metadata as ``precision`` (so also as the
        attribute ``neucomp_precision``).  None (default): ``half`` decides
        and nothing is recorded.  Half keeps 11 significant bits: a stored
        value is within ``2**-11`` of the value relatively (``2**-25``
        absolutely below half's smallest normal number, ``6.1e-5``).
    compression : str
        One of :data:`COMPRESSIONS` (``zip`` by default; ``pxr24``, ``b44``,
        ``b44a``, ``dwaa`` and ``dwab`` are lossy).
    layer_names : str, optional
        One of :data:`LAYER_NAME_SCHEMES`; ``layers`` (and ``default_layer``,
        ``half``) then carry SPEC section 3 names.  ``descriptive``: each is
        stored under :func:`file_layer_name` (``B`` as ``background``,
        ``C_sh3`` as ``colour_sh3``; two layers that would get one name, or a
        layer already named like a descriptive one, are refused);
        ``letters``: as they are.  Recorded in the metadata as
        ``layer_names`` (so also as ``neucomp_layer_names``).  None (default):
        the names as given, nothing recorded (readers take such a stack as
        ``letters``).

    Raises
    ------
    InputError
        Bad path, names, shapes, metadata, half layers, precision (or both
        ``half`` and ``precision`` given), layer names, compression, NaN or
        infinite values, values over the half range in a half layer, or the
        write failed.  The message names the file, and for a failed write
        the system's reason (``No space left on device``, ``Permission
        denied``, ...), whose OSError is the exception's ``__cause__``; a
        failed write leaves no file under ``path`` and an existing one
        untouched.
    """
    name = os.fspath(path)
    p = Path(name)
    if p.suffix.lower() != ".exr":
        raise InputError(f"cannot write {name}: a layer stack is an OpenEXR file and must end in .exr")
    check_output_path(p, name)
    if layer_names is not None:
        layers, default_layer, half = rename_layers(name, layers, layer_names, default_layer, half)
        metadata = _with_key(name, metadata, LAYER_NAMES_KEY, "layer_names", layer_names)
    prepared = _prepare_layers(name, layers)
    if precision is None:
        stored_half = half_layers(name, half, prepared)
    else:
        stored_half = precision_layers(name, precision, half, prepared)
        metadata = _with_key(name, metadata, PRECISION_KEY, "precision", precision)
    if compression not in COMPRESSIONS:
        raise InputError(f"cannot write {name}: unknown compression {compression!r} "
                         f"(choose from {', '.join(COMPRESSIONS)})")

    header: dict[str, Any] = {"compression": COMPRESSIONS[compression], "type": OpenEXR.scanlineimage,
                              "chromaticities": REC709_CHROMATICITIES}
    header.update(_metadata_attributes(name, metadata))
    if default_layer is not None:
        if default_layer not in prepared:
            raise InputError(f"cannot write {name}: the default layer {default_layer!r} is not one of the layers")
        if prepared[default_layer].shape[2] not in (3, 4):
            raise InputError(f"cannot write {name}: the default layer {default_layer!r} has "
                             f"{prepared[default_layer].shape[2]} channels; it needs 3 (RGB) or 4 (RGBA)")
        if UNPREFIXED_LAYER in prepared and default_layer != UNPREFIXED_LAYER:
            raise InputError(f"cannot write {name}: a layer named {UNPREFIXED_LAYER!r} would be confused with "
                             f"the default channels when read back")
        header[DEFAULT_LAYER_ATTRIBUTE] = default_layer

    channels: dict[str, np.ndarray] = {}
    for lname, arr in prepared.items():
        dtype = np.float16 if lname in stored_half else np.float32
        if dtype == np.float16:
            peak = float(np.abs(arr).max())
            if peak > HALF_MAX:
                raise InputError(f"cannot write {name}: layer {lname!r} has values up to {peak:g}, "
                                 f"over the half-float limit {HALF_MAX:g}")
        for k, suffix in enumerate(_suffixes(lname, arr.shape[2])):
            channels[f"{lname}.{suffix}"] = np.ascontiguousarray(arr[:, :, k], dtype=dtype)
    if default_layer is not None:
        for suffix in _suffixes(default_layer, prepared[default_layer].shape[2]):
            channels[suffix] = channels[f"{default_layer}.{suffix}"].copy()

    # Encoded in memory and written by Python: OpenEXR's own file output
    # reports an OS error only as text, and none at all when it happens while
    # its last buffered bytes are flushed (a full disk then leaves a truncated
    # file without an error).  The bytes are the same either way.
    encoded = io.BytesIO()
    try:
        # OpenEXR.File replaces the values of the dict it is given with Channel objects.
        OpenEXR.File(header, dict(channels)).write(encoded)
    except Exception as exc:  # OpenEXR's RuntimeError, ValueError
        raise InputError(f"could not write {name}: {exc}") from None
    try:
        atomic_write_bytes(p, encoded.getbuffer())
    except OSError as exc:
        raise InputError(f"could not write {name}: {exc.strerror or exc}") from exc


def read_layer_stack(path: str | os.PathLike, *, max_pixels: int = DEFAULT_MAX_PIXELS) -> LayerStack:
    """Read a multi-layer OpenEXR file.

    Channels ``<layer>.<suffix>`` are grouped by the text before the last
    dot (``ViewLayer.Combined.R`` is channel ``R`` of ``ViewLayer.Combined``)
    and ordered ``R G B Y A``, then ``c0 c1 ...`` numerically, then the rest
    alphabetically.  Unprefixed channels become the layer ``"rgba"``, unless
    the file records (``neucomp_default_layer``) that they copy a named
    layer and they are equal to it, in which case they are not returned twice.
    Any OpenEXR file can be read; half and uint channels are widened to float32.

    Parameters
    ----------
    path : str or PathLike
        The ``.exr`` file.
    max_pixels : int
        Largest data window accepted (width x height), checked from the header.

    Returns
    -------
    LayerStack

    Raises
    ------
    InputError
        The file does not exist, is a folder, is empty, is not an OpenEXR
        file, is truncated or corrupt, has several parts, subsampled channels
        or a data window over ``max_pixels``, or its metadata is not valid
        JSON, or its ``layer_names`` is not one of :data:`LAYER_NAME_SCHEMES`.
        The message names the file.
    """
    name = os.fspath(path)
    data = read_user_bytes(name, "a layer stack")
    if not data.startswith(b"\x76\x2f\x31\x01"):
        raise InputError(f"{name} is not an OpenEXR file")

    header = exr_header(data, name)
    lo, hi = header["dataWindow"]
    width, height = int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1
    if width * height > max_pixels:
        raise InputError(f"{name} is {width} x {height} = {width * height:,} pixels, more than the limit of "
                         f"{max_pixels:,} pixels")
    if header.get("type") in (OpenEXR.deepscanline, OpenEXR.deeptile):
        raise InputError(f"{name} is a deep OpenEXR image, which is not a layer stack")
    header, raw, part_count = read_exr_channels(data, name)
    if part_count != 1:
        raise InputError(f"{name} has {part_count} parts; only single-part layer stacks are supported")

    groups: dict[str, dict[str, np.ndarray]] = {}
    for cname, pixels in raw.items():
        layer, _, suffix = cname.rpartition(".")
        groups.setdefault(layer, {})[suffix] = pixels
    layers: dict[str, np.ndarray] = {}
    channels: dict[str, list[str]] = {}
    for layer, planes in groups.items():
        order = sorted(planes, key=_channel_key)
        channels[layer] = order
        layers[layer] = np.stack([planes[c].astype(np.float32) for c in order], axis=-1)

    default = header.get(DEFAULT_LAYER_ATTRIBUTE)
    if "" in layers:
        if (isinstance(default, str) and default in layers and channels[default] == channels[""]
                and np.array_equal(layers[default], layers[""], equal_nan=True)):
            del layers[""], channels[""]
        else:
            if UNPREFIXED_LAYER in layers:
                raise InputError(f"{name} has both unprefixed channels and a layer named {UNPREFIXED_LAYER!r}; "
                                 f"they cannot be told apart")
            layers[UNPREFIXED_LAYER] = layers.pop("")
            channels[UNPREFIXED_LAYER] = channels.pop("")
            default = UNPREFIXED_LAYER
    elif default not in layers:
        default = None
    metadata = _read_metadata(name, header)
    return LayerStack(path=name, layers=layers, metadata=metadata, channels=channels, default_layer=default,
                      layer_names=layer_name_scheme(metadata, name))


def stack_basis(layers: Mapping[str, np.ndarray] | LayerStack, name: str) -> np.ndarray:
    """Gather the per-basis slices ``<name>_sh0`` .. ``<name>_sh8`` into one array.

    Parameters
    ----------
    layers : mapping of str to np.ndarray, or LayerStack
        Layers (H, W, C) by name; a LayerStack's under its layer-name scheme
        (``C`` is found as ``colour_sh0`` .. ``colour_sh8`` in a descriptive stack).
    name : str
        Per-basis layer name, e.g. ``"C"`` (SPEC section 3).

    Returns
    -------
    np.ndarray, (9, H, W, C) float32
        Slice i is the layer under SH basis function Y_i.

    Raises
    ------
    InputError
        A slice is missing or the slices differ in shape; the message names
        the file when ``layers`` is a LayerStack.
    """
    source = layers.path if isinstance(layers, LayerStack) else "the given layers"
    mapping = layers.layers if isinstance(layers, LayerStack) else layers
    keys = [basis_layer_name(name, i) for i in range(SH_COUNT)]
    if isinstance(layers, LayerStack):       # the file's names under its scheme (colour_sh0 for C_sh0)
        keys = [layers.name_for(k) for k in keys]
    missing = [k for k in keys if k not in mapping]
    if missing:
        raise InputError(f"per-basis layer {name!r} is incomplete in {source}: "
                         f"{', '.join(missing)} missing")
    slices = [np.asarray(mapping[k], dtype=np.float32) for k in keys]
    slices = [s[:, :, None] if s.ndim == 2 else s for s in slices]
    if any(s.shape != slices[0].shape for s in slices):
        shapes = ", ".join(f"{k} {s.shape}" for k, s in zip(keys, slices))
        raise InputError(f"the per-basis layers of {name!r} in {source} differ in shape: {shapes}")
    return np.stack(slices)


def split_basis(name: str, array: np.ndarray) -> dict[str, np.ndarray]:
    """Split a (9, H, W, C) or (9, H, W) per-basis array into named slices.

    Returns
    -------
    dict of str to np.ndarray
        ``{"<name>_sh<i>": array[i]}`` with each slice (H, W, C) float32
        ((H, W, 1) for a (9, H, W) input).

    Raises
    ------
    InputError
        The first axis is not 9 long or the array is not 3- or 4-dimensional.
    """
    array = np.asarray(array, dtype=np.float32)
    if array.ndim == 3:
        array = array[..., None]
    if array.ndim != 4 or array.shape[0] != SH_COUNT:
        raise InputError(f"per-basis layer {name!r} has shape {array.shape}, expected ({SH_COUNT}, H, W, C)")
    return {basis_layer_name(name, i): array[i] for i in range(SH_COUNT)}


# --------------------------------------------------------------------------- helpers

def _list_names(names: Iterable[str], limit: int = 12) -> str:
    names = list(names)
    return ", ".join(names[:limit]) + (" ..." if len(names) > limit else "")


def _suffixes(layer: str, channels: int) -> list[str]:
    """EXR channel suffixes of a layer: :func:`renderer.layers.channel_names`, with
    ``A`` for the one-channel alpha layer under either scheme (``A.A``, ``matte.A``)."""
    if channels == 1 and layer in ALPHA_LAYERS:
        return ["A"]
    return channel_names(layer, channels)


def _channel_key(suffix: str) -> tuple:
    if suffix in _CHANNEL_RANK:
        return (0, _CHANNEL_RANK[suffix], "")
    if re.fullmatch(r"c\d+", suffix):
        return (1, int(suffix[1:]), "")
    return (2, 0, suffix)


def _prepare_layers(name: str, layers: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    if not layers:
        raise InputError(f"cannot write {name}: there are no layers")
    prepared: dict[str, np.ndarray] = {}
    size = None
    for lname, arr in layers.items():
        if not isinstance(lname, str) or not _LAYER_NAME.fullmatch(lname) or "." in lname:
            raise InputError(f"cannot write {name}: layer name {lname!r} must be printable ASCII "
                             f"without dots or spaces")
        arr = np.asarray(arr)
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise InputError(f"cannot write {name}: layer {lname!r} holds {arr.dtype}, not numbers")
        if arr.ndim == 2:
            arr = arr[:, :, None]
        if arr.ndim != 3 or 0 in arr.shape:
            raise InputError(f"cannot write {name}: layer {lname!r} has shape {arr.shape}, "
                             f"expected (H, W) or (H, W, C)")
        if size is None:
            size = arr.shape[:2]
        elif arr.shape[:2] != size:
            raise InputError(f"cannot write {name}: layer {lname!r} is {arr.shape[1]} x {arr.shape[0]} pixels, "
                             f"the others are {size[1]} x {size[0]}")
        arr = arr.astype(np.float32)
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        if bad:
            raise InputError(f"cannot write {name}: layer {lname!r} has {bad:,} NaN or infinite values")
        prepared[lname] = arr
    return prepared


def _with_key(name: str, metadata, key: str, option: str, value: str):
    """``metadata`` with ``key`` set to the writer option's ``value`` (a key the
    caller also set is refused: the option decides it)."""
    metadata = {} if metadata is None else metadata
    if not isinstance(metadata, Mapping):
        return metadata           # refused with its own message when the header is built
    if key in metadata:
        raise InputError(f"cannot write {name}: the metadata key {key!r} is set by "
                         f"{option}={value!r}; leave it out of the metadata")
    return {**metadata, key: value}


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _metadata_attributes(name: str, metadata: Mapping[str, Any] | None) -> dict[str, str]:
    metadata = {} if metadata is None else metadata
    if not isinstance(metadata, Mapping):
        raise InputError(f"cannot write {name}: metadata must be a dict, not {type(metadata).__name__}")
    bad_keys = [k for k in metadata if not isinstance(k, str) or not k]
    if bad_keys:
        raise InputError(f"cannot write {name}: metadata keys must be non-empty strings, not {bad_keys[0]!r}")
    reserved = sorted(RESERVED_KEYS & set(metadata))
    if reserved:
        raise InputError(f"cannot write {name}: metadata key {reserved[0]!r} is reserved")
    try:
        attributes = {METADATA_ATTRIBUTE: json.dumps(dict(metadata), default=_json_default, allow_nan=False)}
        for key, value in metadata.items():
            attributes[KEY_ATTRIBUTE_PREFIX + key] = (
                value if isinstance(value, str)
                else json.dumps(value, default=_json_default, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise InputError(f"cannot write {name}: metadata is not JSON-serialisable ({exc})") from None
    return attributes


def _read_metadata(name: str, header: Mapping[str, Any]) -> dict[str, Any]:
    text = header.get(METADATA_ATTRIBUTE)
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except (TypeError, ValueError):
        value = None
    if not isinstance(value, dict):
        raise InputError(f"{name} has a corrupt {METADATA_ATTRIBUTE} header attribute (not a JSON object)")
    return value
