"""``neucomp datagen``: generate a training dataset; ``neucomp datagen preview DIR``: its contact sheet.

Exit status: 0 done; 1 stopped because the disk is full (finished scenes are
kept: free space and run the same command again); 2 bad input (a second run
on a folder in use is refused so, naming its lock file); 1 also when a Ray
task failed for good (its worker or node died more often than ``--retries``;
finished scenes are kept, the same command resumes); 130
interrupted (finished scenes are kept; the same command resumes); 143
(through :func:`app.cli.main`) terminated by SIGTERM, which stops a run as
Ctrl-C does.  Worker processes die with ``neucomp datagen`` even when it is
killed outright (:mod:`datagen.parent_death`).
"""
from __future__ import annotations

import argparse
import os
import sys

from renderer.arg_types import float_range, int_range

EXIT_OK, EXIT_DISK_FULL, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
#: A Ray task failed for good: stopped like a full disk (finished scenes kept, the same command resumes).
EXIT_TASK_FAILED = 1


#: upper bounds of the counts (a typo such as ``--count 1000000000`` is refused
#: at once instead of planning a billion scenes).
MAX_COUNT = 1_000_000
MAX_RES = 4096
MAX_SPP = 1_000_000
MAX_WORKERS = 1024
MAX_BOUNCES = 1000
MAX_PREVIEW = 1000
MAX_SEED = 2 ** 63 - 1

_seed = int_range(0, MAX_SEED)
_fraction = float_range(0.0, 1.0)


def _bounded_int(largest: int):
    """An argparse ``type``: a positive integer of at most ``largest`` (:func:`renderer.arg_types.int_range`)."""
    return int_range(1, largest)




def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def add_arguments(subparsers) -> argparse.ArgumentParser:
    """Add the ``datagen`` subcommand (and its ``preview`` form) to an argparse subparsers object."""
    from .defaults import DEFAULT_HOLDOUT, DEFAULT_MAX_BOUNCES, DEFAULT_SPLIT

    p = subparsers.add_parser(
        "datagen", help="generate the synthetic training dataset (paper 3.5)",
        description="Render random scenes (paper 3.5) with the path tracer into one multi-layer EXR per scene "
                    "(every layer of paper Table 1) plus a manifest with the train/val/test split. Kill it at "
                    "any time: the same command resumes. 'neucomp datagen preview DIR' writes DIR/preview.png, "
                    "a contact sheet of backgrounds and final images.")
    p.add_argument("action", nargs="?", choices=["preview", "merge"],
                   help="'preview': write the contact sheet of DIR; 'merge': join the folders of --shard runs "
                        "(DIR...) into --out")
    p.add_argument("dir", nargs="*", metavar="DIR", help="dataset folder (preview), shard folders (merge)")
    p.add_argument("--count", type=_bounded_int(MAX_COUNT), metavar="N", help="number of scenes")
    p.add_argument("--res", type=_bounded_int(MAX_RES), default=128, metavar="PX", help="image size (default 128)")
    p.add_argument("--spp", type=_bounded_int(MAX_SPP), default=512, metavar="N",
                   help="paths per pixel per pass (default 512, as the paper)")
    p.add_argument("--seed", type=_seed, default=0, help="dataset seed (default 0)")
    p.add_argument("--out", "-o", metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--workers", type=_bounded_int(MAX_WORKERS), default=None, metavar="K",
                   help=f"worker processes (default: the CPUs available, here {default_workers()})")
    p.add_argument("--hdri", action="extend", nargs="+", default=[], metavar="DIR",
                   help="folders of extra equirectangular .exr/.hdr panoramas")
    p.add_argument("--holdout", nargs="*", default=None, metavar="SOURCE",
                   help=f"light sources kept out of training (default: {' '.join(DEFAULT_HOLDOUT)})")
    p.add_argument("--bounces", type=_bounded_int(MAX_BOUNCES), default=DEFAULT_MAX_BOUNCES, metavar="N",
                   help=f"scattering events per path (default {DEFAULT_MAX_BOUNCES})")
    p.add_argument("--split", nargs=3, type=_fraction, default=list(DEFAULT_SPLIT), metavar=("TRAIN", "VAL", "TEST"),
                   help="split fractions (default 0.9 0.05 0.05)")
    p.add_argument("--no-builtin-maps", dest="builtin", action="store_false",
                   help="do not use the installed blender-data and open3d maps (only --hdri and procedural)")
    p.add_argument("--resume", action="store_true",
                   help="continue the dataset in --out with the settings its manifest records")
    p.add_argument("--preview-count", type=_bounded_int(MAX_PREVIEW), default=8, metavar="N",
                   help="scenes on the contact sheet (default 8)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    from .executor import add_executor_arguments
    add_executor_arguments(p, "scene")
    return p


def run(args) -> int:
    """Run ``neucomp datagen`` with parsed arguments; returns the exit status."""
    from renderer.errors import InputError

    from .ctrl_c import watching

    try:
        with watching() as ctrl_c:
            # The import loads trimesh, which may swallow a Ctrl-C.
            from .dataset import DiskFullError
            from .executor import TaskFailedError
            ctrl_c.check()
            try:
                if args.action == "preview":
                    return _preview(args)
                if args.action == "merge":
                    return _merge(args)
                return _generate(args, ctrl_c)
            except DiskFullError as exc:
                print(f"neucomp datagen: {exc}; finished scenes are kept, free some space and run the same "
                      "command to resume", file=sys.stderr)
                return EXIT_DISK_FULL
            except TaskFailedError as exc:
                print(f"neucomp datagen: {exc}; finished scenes are kept, run the same command to resume",
                      file=sys.stderr)
                return EXIT_TASK_FAILED
    except InputError as exc:
        print(f"neucomp datagen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as exc:
        done = f"{exc.done} of {exc.total} scenes are done and kept" if hasattr(exc, "done") else \
            "finished scenes are kept"
        how = "terminated (SIGTERM)" if was_terminated(exc) else "interrupted"
        print(f"neucomp datagen: {how}; {done}; run the same command again to resume", file=sys.stderr)
        return EXIT_INTERRUPTED     # app.cli.main says 143 for a SIGTERM


def was_terminated(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt stands for a SIGTERM rather than a Ctrl-C.

    Parameters
    ----------
    exc : BaseException
        What stopped the run: :class:`app.cli.Terminated` (raised by the
        SIGTERM handler of :func:`app.cli.main`), or an exception raised
        while handling one (:class:`datagen.dataset.Interrupted` keeps it as
        its context).

    Returns
    -------
    bool
    """
    terminated = getattr(sys.modules.get("app.cli"), "Terminated", None)
    if terminated is None:
        return False
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, terminated):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _preview(args) -> int:
    from renderer.errors import InputError

    from .preview import contact_sheet

    if len(args.dir) > 1:
        raise InputError(f"datagen preview: one dataset folder, got {len(args.dir)}")
    folder = (args.dir[0] if args.dir else None) or args.out
    if not folder:
        raise InputError("datagen preview: give the dataset folder (neucomp datagen preview DIR)")
    path = contact_sheet(folder, count=args.preview_count)
    print(f"wrote {path}")
    return EXIT_OK


def _generate(args, ctrl_c) -> int:
    from renderer.errors import InputError

    from .dataset import DatasetSettings, generate, plan_dataset
    from .defaults import DEFAULT_HOLDOUT

    if args.dir:
        raise InputError(f"unexpected argument {args.dir[0]!r} (did you mean 'neucomp datagen preview "
                         f"{args.dir[0]}'?)")
    if not args.out:
        raise InputError("--out: give the output folder")
    from .dataset import read_manifest
    if args.count is None and not (args.resume and os.path.isdir(args.out) and read_manifest(args.out)):
        raise InputError("--count: give the number of scenes (a positive integer)")
    holdout = DEFAULT_HOLDOUT if args.holdout is None else tuple(args.holdout)
    settings = DatasetSettings(count=args.count or 1, res=args.res, spp=args.spp, seed=args.seed,
                               max_bounces=args.bounces, hdri=tuple(args.hdri), holdout=holdout,
                               split=tuple(args.split), builtin=args.builtin)
    from .executor import spec_from_args
    workers = args.workers or default_workers()
    spec = spec_from_args(args, workers=workers)
    plan = plan_dataset(settings, args.out, resume=args.resume, workers=workers)
    ctrl_c.check()      # a Ctrl-C while trimesh was imported
    s = plan.settings
    if not args.quiet:
        where = f"{workers} worker(s)" if spec.kind == "local" else \
            f"Ray at {spec.address or 'a local instance'}, {spec.num_cpus:g} CPU(s) per scene"
        shard = f", shard {spec.shard}" if spec.shard else ""
        print(f"neucomp datagen: {s.count} scenes{shard}, {s.res} px, {s.spp} spp, seed {s.seed}, {where}, "
              f"{len(plan.sources)} training light sources + procedural -> {args.out}", file=sys.stderr)
    result = generate(plan, workers=min(workers, s.count), quiet=args.quiet, executor=spec)
    if result.disk_full:
        print(f"neucomp datagen: stopped, the disk is full; {result.done} of {result.total} scenes are finished "
              f"and kept. Free some space and run the same command to resume.", file=sys.stderr)
        return EXIT_DISK_FULL
    rate = f", {result.scenes_per_minute:.2f} scenes/min" if result.rendered else ""
    if spec.kind == "ray":
        rate += f", {result.retries} task(s) rerun by Ray"
    print(f"{result.done} of {result.total} scenes in {args.out} ({result.rendered} rendered in "
          f"{result.seconds:.1f} s{rate})")
    return EXIT_OK


def _merge(args) -> int:
    from renderer.errors import InputError

    from .dataset import merge_shards

    if not args.out:
        raise InputError("datagen merge: give the merged folder with --out")
    result = merge_shards(args.out, args.dir)
    state = "complete" if not result.missing else f"{len(result.missing)} missing (first: {result.missing[0]})"
    print(f"{result.done} of {result.total} scenes in {args.out} ({result.copied} added from "
          f"{len(args.dir)} shard folder(s)); {state}")
    return EXIT_OK
