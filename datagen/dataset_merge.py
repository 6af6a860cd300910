"""Joining the shards of a dataset rendered apart (``neucomp datagen merge``,
:func:`merge_shards`); :mod:`datagen.dataset` re-exports it.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path


from renderer.errors import InputError
from renderer.folder_lock import LOCK_NAME, FolderLockedError, folder_lock


from .dataset import (MANIFEST_NAME, SCENES_DIR, _identity, _write_bytes, _write_manifest,
                      read_manifest, scene_file)
from .dataset_run import _remove_temporaries, _rendered_on, finished_scenes


# ----------------------------------------------------------------- merge ----

@dataclass
class MergeResult:
    """What :func:`merge_shards` did."""

    done: int            #: scenes in the merged folder
    copied: int          #: scene files this merge added
    total: int
    missing: list        #: indices of no shard (empty when complete)


def _link_or_copy(src: Path, dst: Path) -> None:
    """Put ``src``'s bytes under ``dst`` (new), whole or not at all: a hard link, else an atomic copy."""
    try:
        os.link(src, dst)
        return
    except FileExistsError:
        raise
    except OSError:
        pass                        # another filesystem, or no hard links: copy
    _write_bytes(dst, src.read_bytes())


def merge_shards(out_dir: str | os.PathLike, shard_dirs, *, log=None) -> MergeResult:
    """Join the folders of ``neucomp datagen --shard I/N`` runs into one dataset folder.

    Every shard must hold the same dataset (generator version, settings,
    light sources, as :func:`plan_dataset` compares them); ``out_dir`` may be
    new, hold that dataset already, or be one of the shards.  Each scene file
    is hard-linked (or copied, atomically) into ``out_dir``; a scene present
    in two places must have the same bytes.  The merged manifest lists the
    hosts of every shard and says whether the dataset is complete.  Every
    folder involved is locked for the merge (:mod:`renderer.folder_lock`),
    so a shard still being written is refused.

    Raises
    ------
    InputError
        No shard, a folder without a manifest, shards of different datasets,
        a scene whose copies differ, a folder in use.
    """
    log = log or (lambda msg: None)
    out = Path(out_dir)
    shards = [Path(d) for d in shard_dirs]
    if not shards:
        raise InputError("datagen merge: give the shard folders (neucomp datagen merge DIR... --out OUT)")
    manifests = []
    for d in shards:
        m = read_manifest(d) if d.is_dir() else None
        if m is None:
            raise InputError(f"datagen merge: {d} holds no dataset manifest ({MANIFEST_NAME})")
        manifests.append(m)
    first = _identity(manifests[0])
    for d, m in zip(shards, manifests):
        if _identity(m) != first:
            raise InputError(f"datagen merge: {d} holds another dataset than {shards[0]} (its manifest differs "
                             f"in generator version, settings or light sources)")
    existing = read_manifest(out) if out.is_dir() else None
    if existing is not None and _identity(existing) != first:
        raise InputError(f"datagen merge: --out {out} holds another dataset than the shards")
    count = int(manifests[0]["settings"]["count"])
    with contextlib.ExitStack() as locks:
        for d in dict.fromkeys([out.resolve(), *(s.resolve() for s in shards)]):
            try:
                locks.enter_context(folder_lock(d, "neucomp datagen merge"))
            except FolderLockedError as exc:
                raise FolderLockedError(f"{exc} [lock: {d / LOCK_NAME}]", exc.folder, exc.holder) from None
        (out / SCENES_DIR).mkdir(parents=True, exist_ok=True)
        _remove_temporaries(out)
        have = finished_scenes(out, count)
        hosts = _rendered_on(existing, have)
        copied = 0
        for d, m in zip(shards, manifests):
            present = finished_scenes(d, count)
            for host, items in _rendered_on(m, present).items():
                hosts.setdefault(host, set()).update(items)
            if d.resolve() == out.resolve():
                continue
            for k in sorted(present):
                src, dst = d / scene_file(k), out / scene_file(k)
                if k in have:
                    if src.read_bytes() != dst.read_bytes():
                        raise InputError(f"datagen merge: {src} and {dst} differ: two renders of scene {k} "
                                         f"with other bytes (the shards are not of one dataset)")
                    continue
                _link_or_copy(src, dst)
                have.add(k)
                copied += 1
        manifest = {k: v for k, v in manifests[0].items() if k not in ("shard", "rendered_on", "complete")}
        manifest["complete"] = len(have) == count
        manifest["rendered_on"] = {h: sorted(v & have) for h, v in sorted(hosts.items()) if v & have}
        manifest["merged_from"] = [str(d.resolve()) for d in shards]
        _write_manifest(out, manifest)
    missing = [k for k in range(count) if k not in have]
    log(f"merged {len(shards)} shard(s) into {out}: {len(have)} of {count} scenes ({copied} added)")
    return MergeResult(len(have), copied, count, missing)
