"""Reading a training dataset (SPEC §4) into a decoded tensor cache.

A dataset is what ``neucomp datagen`` writes (:mod:`datagen.dataset`): a
folder with ``manifest.json`` and one multi-layer EXR per scene holding every
layer of paper Table 1 under the names of :mod:`renderer.layers` (``B``,
``A``, ``C_sh<i>``, ``Rspec_sh<i>``, ``Rglossy_sh<i>``, ``SspecB_sh<i>``,
``SglossyB_sh<i>``, ``Sdiffn_sh<i>``, ``Sdiffd_sh<i>``, ``I``, ``R``, ``S``,
``M``), read with :func:`renderer.layer_stack.read_layer_stack`.

From the manifest (``"format": "neucomp-dataset"``) the networks use ``scenes``, a list of
``{"index", "file", "split"}`` with ``file`` relative to the dataset folder
and ``split`` one of ``train``, ``val``, ``test``; ``complete`` (false while
the generator is still running: scenes whose files do not exist yet are left
out then, while a complete dataset with a missing file is an error); and,
for the real-photo check, ``holdout_sources``.  The rest (generator version,
settings, sources) is summarised by :func:`manifest_summary`.

Per scene, the SH lighting (9 numbers, windowed, as rendered) is the stack
metadata's ``sh`` (also found at ``lighting.sh``).

Decoding EXRs is slow next to training arithmetic, so a split is decoded once
into ``<dataset>/.neucomp-cache/<split>.npy``: a float16 array
``(N, CHANNELS, H, W)`` (channel layout :data:`CHANNELS`), memory-mapped on
later runs, with ``<split>.json`` beside it (scene names, SH, and a
fingerprint of the scene files: a changed, added or removed scene rebuilds
the cache).  Both are written to temporary names and renamed; the temporary
of a decoding killed outright is removed by the next open_split.
"""
from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from renderer.atomic import atomic_path, atomic_write_text, remove_stale_temporaries
from renderer.errors import InputError
from renderer.layers import LAYERS, basis_layer_name
from renderer.sh import SH_COUNT

MANIFEST_NAME = "manifest.json"
#: The manifest's ``format`` (``datagen.dataset.MANIFEST_FORMAT``).
MANIFEST_FORMAT = "neucomp-dataset"
CACHE_DIR_NAME = ".neucomp-cache"
#: Bumped when the cache layout changes.
CACHE_VERSION = 1
SPLITS = ("train", "val", "test")
_HALF_MAX = 65504.0


def _channel_table() -> dict[str, tuple[int, int, bool]]:
    """Layer → (first channel, channels per slice, per basis), in LAYERS order."""
    table, start = {}, 0
    for name, d in LAYERS.items():
        table[name] = (start, d.channels, d.per_basis)
        start += d.channels * (SH_COUNT if d.per_basis else 1)
    return table


#: Layer name → (first channel in the cache, channels, per basis).  Per-basis
#: layers take ``9 × channels`` consecutive channels, basis-major.
CHANNELS = _channel_table()
CHANNEL_COUNT = sum(c * (SH_COUNT if pb else 1) for _, c, pb in CHANNELS.values())


def layer_span(name: str) -> tuple[int, int]:
    """``(start, stop)`` channel range of a layer in the cache."""
    start, ch, pb = CHANNELS[name]
    return start, start + ch * (SH_COUNT if pb else 1)


@dataclass
class Manifest:
    """The parts of a dataset manifest the networks use."""

    path: Path
    scenes: list[str]
    split: dict[str, list[str]]
    raw: dict = field(default_factory=dict)


def read_manifest(data_dir: str | os.PathLike) -> Manifest:
    """Read ``<data_dir>/manifest.json`` (module docstring for the keys).

    Raises
    ------
    InputError
        The folder or manifest is missing or not a Neucomp dataset manifest,
        or its scene list is malformed; the message names the file and entry.
    """
    folder = Path(data_dir)
    path = folder / MANIFEST_NAME
    if not folder.is_dir():
        raise InputError(f"dataset folder {folder} does not exist (make one with 'neucomp datagen')")
    if not path.is_file():
        raise InputError(f"{path} does not exist: {folder} is not a dataset (make one with 'neucomp datagen')")
    # Read here rather than with datagen.dataset.read_manifest: importing the
    # generator (scenes, meshes, trimesh) costs seconds for a JSON file.
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the dataset manifest ({exc})") from None
    if not isinstance(raw, dict) or raw.get("format") != MANIFEST_FORMAT:
        raise InputError(f"{path} is not a Neucomp dataset manifest")
    entries = raw.get("scenes")
    if not isinstance(entries, list) or not entries:
        raise InputError(f"{path}: 'scenes' must be a non-empty list of scenes")
    complete = bool(raw.get("complete", True))
    files: list[str] = []
    split: dict[str, list[str]] = {name: [] for name in SPLITS}
    for k, e in enumerate(entries):
        f = e.get("file") if isinstance(e, dict) else None
        which = e.get("split") if isinstance(e, dict) else None
        if not isinstance(f, str) or not f:
            raise InputError(f"{path}: scenes[{k}] names no file")
        if which not in split:
            raise InputError(f"{path}: scenes[{k}] has split {which!r}, not one of {', '.join(SPLITS)}")
        if not complete and not (folder / f).is_file():
            continue  # not rendered yet
        files.append(f)
        split[which].append(f)
    return Manifest(path=path, scenes=files, split=split, raw=raw)


def manifest_summary(manifest: Manifest) -> dict:
    """A short JSON-ready record of a dataset for model metadata and run configs."""
    raw = manifest.raw
    summary: dict[str, Any] = {"path": str(manifest.path.parent), "scenes": len(manifest.scenes),
                               "split": {k: len(v) for k, v in manifest.split.items()},
                               "complete": bool(raw.get("complete", True))}
    for key in ("generator", "generator_version", "settings", "render"):
        if key in raw:
            summary[key] = raw[key]
    for key in ("sources", "holdout_sources"):
        if isinstance(raw.get(key), list):
            summary[key] = [x.get("name") if isinstance(x, dict) else x for x in raw[key]]
    return summary


def scene_sh(metadata: dict, where: str) -> np.ndarray:
    """The scene's SH lighting (9,) from its stack metadata (module docstring).

    Raises InputError naming ``where`` when no 9 finite numbers are found.
    """
    candidates = [("sh",), ("lighting", "sh")]
    for path in candidates:
        v: Any = metadata
        for key in path:
            v = v.get(key) if isinstance(v, dict) else None
        if v is not None:
            try:
                c = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                c = None
            if c is not None and c.shape == (SH_COUNT,) and np.all(np.isfinite(c)):
                return c
            raise InputError(f"{where}: metadata '{'.'.join(path)}' is not 9 finite SH coefficients")
    raise InputError(f"{where} has no SH lighting in its metadata (looked for "
                     f"{', '.join('.'.join(p) for p in candidates)})")


def pack_scene(layers: dict[str, np.ndarray], where: str) -> np.ndarray:
    """Pack one scene's layers (each (H, W, C)) into ``(CHANNELS, H, W)`` float32.

    Raises InputError naming ``where`` for a missing layer or a wrong channel count.
    """
    first = layers.get("B")
    if first is None:
        raise InputError(f"{where} has no layer 'B' (is it a dataset scene?)")
    h, w = first.shape[:2]
    out = np.empty((CHANNEL_COUNT, h, w), np.float32)
    for name, (start, ch, per_basis) in CHANNELS.items():
        names = [basis_layer_name(name, i) for i in range(SH_COUNT)] if per_basis else [name]
        for k, lname in enumerate(names):
            a = layers.get(lname)
            if a is None:
                raise InputError(f"{where} has no layer {lname!r} (a dataset scene holds all of paper Table 1)")
            if a.shape != (h, w, ch):
                raise InputError(f"{where}: layer {lname!r} has shape {a.shape}, expected {(h, w, ch)}")
            out[start + k * ch:start + (k + 1) * ch] = np.moveaxis(a, -1, 0)
    return out


class Dataset:
    """One split of a dataset, decoded into the memory-mapped cache.

    Attributes
    ----------
    layers : np.ndarray, (N, CHANNEL_COUNT, H, W) float16 (memory-mapped)
    sh : np.ndarray, (N, 9) float32 ground-truth lighting
    names : list of str, scene files relative to the dataset folder
    manifest : Manifest
    """

    def __init__(self, layers: np.ndarray, sh: np.ndarray, names: list[str], manifest: Manifest, split: str):
        self.layers, self.sh, self.names, self.manifest, self.split = layers, sh, names, manifest, split

    def __len__(self) -> int:
        return len(self.names)

    @property
    def size(self) -> tuple[int, int]:
        """(H, W) of the scenes."""
        return int(self.layers.shape[2]), int(self.layers.shape[3])

    def batch(self, indices: Sequence[int], names: Iterable[str]) -> dict[str, np.ndarray]:
        """Some layers of some scenes, float32.

        Parameters
        ----------
        indices : sequence of int
            Scenes, in the order wanted.
        names : iterable of str
            Layer names (``B``, ``Sdiffn`` ...); ``"sh"`` gives the lighting.

        Returns
        -------
        dict: plain layers (n, C, H, W), per-basis layers (n, 9, C, H, W),
        ``sh`` (n, 9).
        """
        idx = np.asarray(indices, dtype=np.int64)
        order = np.argsort(idx, kind="stable")  # memory-mapped reads in file order
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))
        out = {}
        for name in names:
            if name == "sh":
                out["sh"] = np.ascontiguousarray(self.sh[idx], dtype=np.float32)
                continue
            start, stop = layer_span(name)
            a = np.asarray(self.layers[idx[order], start:stop], dtype=np.float32)[inverse]
            _, ch, per_basis = CHANNELS[name]
            if per_basis:
                a = a.reshape(len(idx), SH_COUNT, ch, *a.shape[-2:])
            out[name] = a
        return out


def cache_folder(data_dir: str | os.PathLike) -> Path:
    """Where a dataset's decoded cache lives."""
    return Path(data_dir) / CACHE_DIR_NAME


def _fingerprint(folder: Path, names: list[str]) -> list:
    rows = []
    for n in names:
        p = folder / n
        try:
            st = p.stat()
        except OSError:
            raise InputError(f"dataset scene {p} is listed in {folder / MANIFEST_NAME} but does not exist") from None
        rows.append([n, st.st_size, st.st_mtime_ns])
    return rows


def open_split(data_dir: str | os.PathLike, split: str, *, progress: bool = True,
               limit: int | None = None) -> Dataset:
    """Open one split of a dataset, decoding it into the cache first if needed.

    Parameters
    ----------
    data_dir : str or PathLike
        The dataset folder.
    split : str
        ``train``, ``val`` or ``test``.
    progress : bool
        Show a progress bar while decoding.
    limit : int, optional
        Use only the first ``limit`` scenes of the split (its own cache file).

    Raises
    ------
    InputError
        Bad manifest, an empty split, a missing or incomplete scene file
        (named), or scenes of different sizes.
    """
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}: choose one of {', '.join(SPLITS)}")
    manifest = read_manifest(data_dir)
    folder = manifest.path.parent
    names = manifest.split[split][:limit] if limit else manifest.split[split]
    if not names:
        raise InputError(f"{manifest.path}: split '{split}' has no scenes")
    cache = cache_folder(folder)
    stem = split if not limit else f"{split}-first{limit}"
    npy, index = cache / f"{stem}.npy", cache / f"{stem}.json"
    # What a decoding killed by SIGKILL left (a split's worth of pixels);
    # one that a live decoding holds stays (and a read-only dataset keeps its own).
    with contextlib.suppress(OSError):
        remove_stale_temporaries(cache)
    fingerprint = _fingerprint(folder, names)
    info = _read_index(index)
    if (info is not None and info.get("version") == CACHE_VERSION and info.get("fingerprint") == fingerprint
            and npy.is_file()):
        try:
            layers = np.load(npy, mmap_mode="r")
        except (OSError, ValueError):
            layers = None
        if layers is not None and layers.shape[:2] == (len(names), CHANNEL_COUNT) and layers.dtype == np.float16:
            return Dataset(layers, np.asarray(info["sh"], np.float32), names, manifest, split)
    sh = _build_cache(folder, names, npy, progress, split)
    atomic_write_text(index, json.dumps({"version": CACHE_VERSION, "split": split, "names": names,
                                         "fingerprint": fingerprint, "sh": sh.tolist(),
                                         "channels": {k: list(v) for k, v in CHANNELS.items()}}))
    return Dataset(np.load(npy, mmap_mode="r"), sh.astype(np.float32), names, manifest, split)


def _read_index(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _build_cache(folder: Path, names: list[str], npy: Path, progress: bool, split: str) -> np.ndarray:
    from renderer.layer_stack import read_layer_stack
    npy.parent.mkdir(parents=True, exist_ok=True)
    sh = np.zeros((len(names), SH_COUNT), np.float64)
    iterator: Iterable = enumerate(names)
    if progress:
        from tqdm import tqdm
        iterator = tqdm(iterator, total=len(names), desc=f"decoding {split} scenes", unit="scene")
    out = None
    with atomic_path(npy) as tmp:
        for k, name in iterator:
            where = str(folder / name)
            stack = read_layer_stack(folder / name)
            packed = pack_scene(stack.layers, where)
            if out is None:
                out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float16,
                                                shape=(len(names), CHANNEL_COUNT) + packed.shape[1:])
            elif packed.shape[1:] != out.shape[2:]:
                raise InputError(f"{where} is {packed.shape[2]}x{packed.shape[1]} pixels but the first scene of "
                                 f"the split is {out.shape[3]}x{out.shape[2]}: a dataset has one resolution")
            out[k] = np.clip(packed, -_HALF_MAX, _HALF_MAX)
            sh[k] = scene_sh(stack.metadata, where)
        out.flush()
        del out
    return sh
