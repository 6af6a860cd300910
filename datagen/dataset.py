"""Writing (and reading) a training dataset: one multi-layer EXR per scene and a manifest.

Layout of a dataset folder::

    DIR/manifest.json            generator version, settings, seed, sources, scene list, split
    DIR/scenes/scene_000000.exr  one layer stack per scene (SPEC section 4)
    DIR/preview.png              written by ``neucomp datagen preview DIR``

A scene file holds every layer of paper Table 1 (SPEC section 3): ``B``,
``A``, ``I``, ``R``, ``S``, ``M`` as 32-bit floats and the per-basis slices
``C_sh<i>``, ``Rspec_sh<i>``, ``Rglossy_sh<i>``, ``SspecB_sh<i>``,
``SglossyB_sh<i>``, ``Sdiffn_sh<i>``, ``Sdiffd_sh<i>`` (i = 0..8) as half
floats; ``I`` is also the unprefixed RGB a viewer shows first.  Its header
(:func:`renderer.layer_stack.write_layer_stack` metadata) carries the SH
lighting (windowed, as rendered, and before windowing, with the window),
the lighting's components, camera, objects and materials, floor, the scene's
seed and the generator version.  Files are written to a temporary name and
renamed (:mod:`renderer.atomic`), so a killed run leaves no partial scene.

Reproducibility: scene ``k`` of a dataset of seed ``S`` is drawn from a
generator seeded with ``scene_seed(S, k)`` (a SHA-256 hash of both) and
rendered by one worker alone with random streams derived from the same seed,
so its bytes depend on neither the number of workers nor the order scenes
finish in nor on resuming (OpenEXR's ZIP compression is deterministic; the
determinism test compares bytes).  The split (train/val/test) of a scene is
a hash of (S, k) as well, so it does not change when a dataset is extended.

Resuming: the same command on the same folder skips the scene files that
exist (temporary files of a killed run are removed); a folder holding the
manifest of a dataset with other settings is refused unless ``resume=True``,
which continues that dataset with the settings its manifest records.
Ctrl-C and SIGTERM stop a run within seconds (the workers are stopped, the
scenes in flight dropped, their temporaries removed); a parent killed
outright takes its workers with it (:mod:`datagen.parent_death`), so no
orphan goes on rendering into the folder.

One run per folder: :func:`generate` holds the folder's lock
(:mod:`renderer.folder_lock`, ``DIR/.neucomp.lock``) for the whole run, so a
second ``neucomp datagen`` on the same folder is refused with a message; the
kernel releases the lock of a killed run, which never blocks the next one.

Where the scenes are rendered (:mod:`datagen.executor`): this host's process
pool (the default), or a Ray cluster, one task per scene: the task returns
the scene's bytes (:func:`scene_bytes`) and this process, which holds the
lock, writes them atomically, so the workers need no shared storage and
nothing a lost worker did can reach the folder; a lost task is rerun by Ray.
``--shard I/N`` renders the scenes ``k % N == I`` only (the manifest says
which shard), and :func:`merge_shards` joins shard folders.  The manifest's
``rendered_on`` lists, per host, the scenes it rendered (saved every
:data:`MANIFEST_SAVE_SECONDS`, on Ctrl-C and at the end: the scenes of a run
killed outright since its last save are not listed).

Modules: the settings, plan, scene files and manifest are here; the run over the
scenes (process pool or Ray, signals, resume) is :mod:`datagen.dataset_run` and the
merge of shards :mod:`datagen.dataset_merge`; their names are importable from here.
"""
from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from renderer.atomic import atomic_write_bytes, atomic_write_text
from renderer.errors import InputError, NeucompError
from renderer.layer_stack import split_basis, write_layer_stack

from .defaults import DEFAULT_SPLIT
from .heap import keep_freed_memory
from .lighting import DEFAULT_HOLDOUT, LightSource, builtin_sources, load_sources
from .parent_death import die_with_parent
from .scene import random_scene
from .tracer import DEFAULT_MAX_BOUNCES, PER_BASIS_FG, PathTracer, RenderSettings

#: Version of the generator; bump whenever scene files would change.  1.1: the
#: per-ray work in compiled float64 kernels (1.0: float32 numpy), same estimators.
GENERATOR_VERSION = "1.1"
MANIFEST_NAME = "manifest.json"
SCENES_DIR = "scenes"
MANIFEST_FORMAT = "neucomp-dataset"
SPLIT_NAMES = ("train", "val", "test")
# No max_tasks_per_child: on Python 3.11 a ProcessPoolExecutor whose workers
# retire after N tasks deadlocks when they exit (seen here: the run stopped at
# exactly 2 x 100 scenes, twice).  Memory per worker is flat, so none is needed.
TASKS_PER_WORKER = None
#: The manifest (with the hosts that rendered what) is rewritten at most this often during a run.
MANIFEST_SAVE_SECONDS = 30.0


class DiskFullError(NeucompError):
    """The disk filled up while writing a scene (errno ENOSPC)."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped a run; the finished scenes are kept.

    Attributes
    ----------
    done : int, scene files present after the stop.
    total : int, scenes of the dataset.
    """

    def __init__(self, done: int, total: int):
        super().__init__(f"{done} of {total} scenes done")
        self.done = done
        self.total = total


@dataclass(frozen=True)
class DatasetSettings:
    """What defines a dataset (two folders with equal settings hold the same files).

    Attributes
    ----------
    count : int, number of scenes.
    res : int, image width and height in pixels.
    spp : int, paths per pixel per pass.
    seed : int, dataset seed.
    max_bounces : int, scattering events per path.
    hdri : tuple of str, extra panorama folders (absolute paths).
    holdout : tuple of str, source names kept out of training.
    split : tuple of 3 floats, train / val / test fractions.
    builtin : bool, use the installed blender-data and open3d maps (besides ``hdri``).
    """

    count: int
    res: int = 128
    spp: int = 512
    seed: int = 0
    max_bounces: int = DEFAULT_MAX_BOUNCES
    hdri: tuple = ()
    holdout: tuple = DEFAULT_HOLDOUT
    split: tuple = DEFAULT_SPLIT
    builtin: bool = True

    def as_dict(self) -> dict:
        return {"count": self.count, "res": self.res, "spp": self.spp, "seed": self.seed,
                "max_bounces": self.max_bounces, "hdri": list(self.hdri), "holdout": list(self.holdout),
                "split": list(self.split), "builtin": bool(self.builtin)}

    @classmethod
    def from_dict(cls, d: dict) -> DatasetSettings:
        try:
            return cls(count=int(d["count"]), res=int(d["res"]), spp=int(d["spp"]), seed=int(d["seed"]),
                       max_bounces=int(d["max_bounces"]), hdri=tuple(d["hdri"]), holdout=tuple(d["holdout"]),
                       split=tuple(float(x) for x in d["split"]), builtin=bool(d.get("builtin", True))).validate()
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"manifest settings are incomplete or invalid ({exc})") from None

    def validate(self) -> DatasetSettings:
        """Raise :class:`InputError` naming the first bad setting; return self."""
        for name in ("count", "res", "spp", "max_bounces"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                flag = "bounces" if name == "max_bounces" else name
                raise InputError(f"--{flag}: must be a positive integer, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InputError(f"--seed: must be a non-negative integer, got {self.seed!r}")
        if self.res > 4096:
            raise InputError(f"--res: {self.res} is more than the largest supported 4096 px")
        sp = self.split
        if len(sp) != 3 or any(not math.isfinite(x) or x < 0 for x in sp) or abs(sum(sp) - 1.0) > 1e-6:
            raise InputError(f"--split: needs three non-negative fractions that sum to 1, got {list(sp)}")
        return self


def scene_seed(dataset_seed: int, index: int) -> int:
    """Seed of scene ``index``: the first 63 bits of SHA-256 of ``"<seed>/<index>"``."""
    h = hashlib.sha256(f"neucomp-datagen/{int(dataset_seed)}/{int(index)}".encode()).digest()
    return int.from_bytes(h[:8], "little") & ((1 << 63) - 1)


def scene_split(dataset_seed: int, index: int, fractions=DEFAULT_SPLIT) -> str:
    """``train``, ``val`` or ``test`` for scene ``index``, from a hash of (seed, index)."""
    h = hashlib.sha256(f"neucomp-split/{int(dataset_seed)}/{int(index)}".encode()).digest()
    u = int.from_bytes(h[:8], "little") / 2.0 ** 64
    edge = 0.0
    for name, frac in zip(SPLIT_NAMES, fractions):
        edge += frac
        if u < edge:
            return name
    return SPLIT_NAMES[-1]


def scene_file(index: int) -> str:
    """Path of scene ``index`` relative to the dataset folder."""
    return f"{SCENES_DIR}/scene_{index:06d}.exr"


@dataclass
class DatasetPlan:
    """Everything a worker needs to render scenes of one dataset."""

    settings: DatasetSettings
    out_dir: str
    sources: list = field(default_factory=list)   #: training LightSources
    holdout_sources: list = field(default_factory=list)
    nthreads: int = 1

    def manifest(self) -> dict:
        s = self.settings
        scenes = [{"index": k, "file": scene_file(k), "split": scene_split(s.seed, k, s.split)}
                  for k in range(s.count)]
        counts = {name: sum(1 for x in scenes if x["split"] == name) for name in SPLIT_NAMES}
        return {"format": MANIFEST_FORMAT, "generator": "neucomp.datagen", "generator_version": GENERATOR_VERSION,
                "settings": s.as_dict(),
                "render": RenderSettings(s.res, s.res, s.spp, s.max_bounces).as_dict(),
                "sources": [x.as_dict() for x in self.sources],
                "holdout_sources": [x.as_dict() for x in self.holdout_sources],
                "procedural_lighting": True,
                "layers": {"float32": ["B", "A", "I", "R", "S", "M"],
                           "half_per_basis": list(PER_BASIS_FG)},
                "split_counts": counts, "scenes": scenes, "complete": False}


# ---------------------------------------------------------------- render ----

def scene_layers(plan: DatasetPlan, index: int) -> tuple[dict, dict]:
    """Draw and render scene ``index``: (layers for the file, header metadata)."""
    s = plan.settings
    seed = scene_seed(s.seed, index)
    scene = random_scene(np.random.default_rng(seed), plan.sources, seed=seed)
    rs = RenderSettings(s.res, s.res, s.spp, s.max_bounces, nthreads=plan.nthreads)
    out = PathTracer(scene, rs, seed=seed).render()
    layers = {name: out[name] for name in ("B", "A", "I", "R", "S", "M")}
    for name in PER_BASIS_FG:
        layers.update(split_basis(name, out[name]))
    meta = {"generator": "neucomp.datagen", "generator_version": GENERATOR_VERSION,
            "dataset_seed": s.seed, "scene_index": index, "scene_seed": seed,
            "split": scene_split(s.seed, index, s.split),
            "sh": scene.lighting.sh, "sh_unwindowed": scene.lighting.sh_unwindowed,
            "window": scene.lighting.window, "render": rs.as_dict()}
    desc = scene.as_dict()
    meta.update({"lighting": desc["lighting"], "camera": desc["camera"], "objects": desc["objects"],
                 "foreground": desc["foreground"], "floor": desc["floor"]})
    return layers, meta


def _is_disk_full(exc: BaseException) -> bool:
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def write_scene(plan: DatasetPlan, index: int) -> str:
    """Render scene ``index`` and write it atomically; returns its path.

    Raises
    ------
    DiskFullError
        The disk is full (nothing is left under the scene's name).
    InputError
        The file could not be written for another reason.
    """
    layers, meta = scene_layers(plan, index)
    path = os.path.join(plan.out_dir, scene_file(index))
    try:
        write_layer_stack(path, layers, meta, default_layer="I", half=True)
    except (InputError, OSError) as exc:
        if _is_disk_full(exc):
            raise DiskFullError(f"the disk is full: could not write {path}") from None
        raise
    return path


def scene_bytes(plan: DatasetPlan, index: int) -> bytes:
    """Render scene ``index`` and return its file's bytes (what :func:`write_scene` writes).

    The task of a Ray worker (:mod:`datagen.executor`): it writes the scene
    under its own name into a private temporary folder and reads it back, so
    the bytes are those of the local path; the driver writes them into the
    dataset folder.
    """
    import tempfile
    keep_freed_memory()
    layers, meta = scene_layers(plan, index)
    with tempfile.TemporaryDirectory(prefix="neucomp-scene-") as tmp:
        path = Path(tmp) / Path(scene_file(index)).name
        write_layer_stack(path, layers, meta, default_layer="I", half=True)
        return path.read_bytes()


def _write_bytes(path: Path, data: bytes) -> None:
    """``data`` under ``path``, atomically; a full disk is :class:`DiskFullError`, any
    other failure :class:`InputError`, both naming ``path``."""
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        if _is_disk_full(exc):
            raise DiskFullError(f"the disk is full: could not write {path}") from None
        raise InputError(f"could not write {path}: {exc}") from None


def _write_scene_bytes(out_dir: Path, index: int, data: bytes) -> None:
    _write_bytes(out_dir / scene_file(index), data)


_WORKER_PLAN: DatasetPlan | None = None


def _init_worker(plan: DatasetPlan, parent_pid: int | None = None) -> None:
    global _WORKER_PLAN
    # First of all: a parent killed outright (SIGKILL) takes its workers with
    # it, instead of leaving them rendering into the folder (Linux).
    die_with_parent(parent_pid)
    _WORKER_PLAN = plan
    keep_freed_memory()
    # The parent handles Ctrl-C and stops the workers.  They were started with
    # SIGINT blocked (_sigint_blocked); ignoring it discards one sent since.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _worker_scene(index: int) -> int:
    write_scene(_WORKER_PLAN, index)
    return index


# -------------------------------------------------------------- manifest ----

def read_manifest(out_dir: str | os.PathLike) -> dict | None:
    """The manifest of a dataset folder, or None if there is none.

    Raises
    ------
    InputError
        The manifest is not valid JSON or not a Neucomp dataset manifest.
    """
    p = Path(out_dir) / MANIFEST_NAME
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{p}: cannot read the dataset manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise InputError(f"{p} is not a Neucomp dataset manifest")
    return data


def _identity(manifest: dict) -> dict:
    return {"generator_version": manifest.get("generator_version"), "settings": manifest.get("settings"),
            "sources": [s.get("name") for s in manifest.get("sources", [])]}


def _write_manifest(out_dir: Path, manifest: dict) -> None:
    try:
        atomic_write_text(out_dir / MANIFEST_NAME, json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    except OSError as exc:
        if _is_disk_full(exc):
            raise DiskFullError(f"the disk is full: could not write {out_dir / MANIFEST_NAME}") from None
        raise InputError(f"could not write {out_dir / MANIFEST_NAME}: {exc}") from None


def _sources_from_manifest(items) -> list[LightSource]:
    return [LightSource(x["name"], x["kind"], x["path"], tuple(float(v) for v in x["sh"])) for x in items]


def plan_dataset(settings: DatasetSettings, out_dir: str | os.PathLike, *, resume: bool = False,
                 workers: int = 1, use_cache: bool = True) -> DatasetPlan:
    """Check the inputs and the output folder and make the plan of a run.

    With ``resume`` and an existing manifest, the manifest's settings and
    sources are used; without it, a manifest of other settings is refused.

    Raises
    ------
    InputError
        Bad settings, an unusable output folder, a manifest of another
        dataset, unreadable ``--hdri`` maps.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    existing = read_manifest(out) if out.is_dir() else None
    nthreads = 0 if workers == 1 else 1
    if existing is not None and resume:
        s = DatasetSettings.from_dict(existing["settings"])
        try:
            srcs = _sources_from_manifest(existing.get("sources", []))
            hold = _sources_from_manifest(existing.get("holdout_sources", []))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{out / MANIFEST_NAME}: corrupt source list ({exc})") from None
        if existing.get("generator_version") != GENERATOR_VERSION:
            raise InputError(f"{out / MANIFEST_NAME}: made by generator version {existing.get('generator_version')}, "
                             f"this is {GENERATOR_VERSION}; its scenes cannot be continued — use a new folder")
        return DatasetPlan(s, str(out), srcs, hold, nthreads)
    settings = settings.validate()
    hdri = tuple(str(Path(h).resolve()) for h in settings.hdri)
    settings = DatasetSettings(settings.count, settings.res, settings.spp, settings.seed, settings.max_bounces,
                               hdri, tuple(settings.holdout), tuple(settings.split), bool(settings.builtin))
    sources = load_sources(hdri, builtin=settings.builtin, use_cache=use_cache)
    names = {s.name for s in sources}
    # The default hold-outs may be absent (blender-data not installed, or
    # built-in maps off); a name the user typed must name a map.
    known = names | {n for n, _, _ in builtin_sources()} | set(DEFAULT_HOLDOUT)
    unknown = [h for h in settings.holdout if h not in known]
    if unknown:
        raise InputError(f"--holdout: no light source named {unknown[0]!r} "
                         f"(sources: {', '.join(sorted(names)) or 'none'})")
    train = [s for s in sources if s.name not in settings.holdout]
    hold = [s for s in sources if s.name in settings.holdout]
    plan = DatasetPlan(settings, str(out), train, hold, nthreads)
    if existing is not None:
        mine = _identity(plan.manifest())
        theirs = _identity(existing)
        if mine != theirs:
            diff = [k for k in ("generator_version", "settings", "sources") if mine[k] != theirs[k]]
            detail = ""
            if "settings" in diff and isinstance(theirs["settings"], dict):
                keys = [k for k in mine["settings"] if mine["settings"].get(k) != theirs["settings"].get(k)]
                detail = f" ({', '.join(keys)})"
            raise InputError(f"--out {out}: holds another dataset (its manifest differs in "
                             f"{', '.join(diff)}{detail}); use a new folder, or --resume to continue that "
                             f"dataset with its own settings")
    return plan


# The run and the merge of shards have their own modules (importable from here).
from .dataset_merge import MergeResult, _link_or_copy, merge_shards  # noqa: E402,F401
from .dataset_run import (RunResult, _generate_locked, _progress, _ray_loop, _remove_temporaries,  # noqa: E402,F401
                          _render_on_ray, _rendered_on, _sigint_blocked, _sigint_ignored, _stop_workers,
                          finished_scenes, generate)
