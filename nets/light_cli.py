"""``neucomp lighting fit`` and ``neucomp lighting eval``: the lighting prior
learnt from the panorama library, and its leave-panorama-out evaluation.

Both read the library that ``neucomp lighting fetch`` puts in its cache
(:mod:`datagen.light_library`).  The evaluation photographs every real
capture that may be used commercially; the prior that estimates its photos is
learnt from every other panorama of the library, real or synthetic
(:mod:`nets.light_eval`).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

DEFAULT_PRIOR_OUT = os.path.join("out", "light_prior.npz")
DEFAULT_EVAL_OUT = os.path.join("out", "eval-light")
#: Weight of a synthetic panorama in the prior, against 1 for a real capture.
#: 0: leave-panorama-out on the 30 real scenes gave the same shape figures
#: with the synthetic skies and rooms at weight 0.25 or 0.5, and a brightness
#: biased low (median c0 ratio 0.86 and 0.78 against 1.05 without them).
SYNTHETIC_WEIGHT = 0.0


def add_fit_arguments(sub) -> argparse.ArgumentParser:
    """Add ``fit`` to the ``lighting`` subcommands."""
    p = sub.add_parser("fit", help="learn the lighting prior from the panorama library",
                       description="Learn the prior of the lighting estimate (nets/light_prior.py) from every "
                                   "panorama of the fetched library that may be used commercially.")
    p.add_argument("--cache", metavar="DIR", help="library cache (default: neucomp lighting fetch's)")
    p.add_argument("--out", default=DEFAULT_PRIOR_OUT, metavar="FILE",
                   help=f"prior file to write (default {DEFAULT_PRIOR_OUT}; the shipped one is "
                        "resources/models/light_prior.npz)")
    p.add_argument("--aligned", action="store_true",
                   help="learn the aligned prior, for a light azimuth the user gives (each panorama turned so "
                        "that its dominant direction is at azimuth 0; the shipped one is "
                        "resources/models/light_prior_aligned.npz)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    _add_weight(p)
    from .cli import _add_overwrite_shipped
    _add_overwrite_shipped(p)
    return p


def add_eval_arguments(sub) -> argparse.ArgumentParser:
    """Add ``eval`` to the ``lighting`` subcommands."""
    p = sub.add_parser("eval", help="leave-panorama-out evaluation of the lighting estimate",
                       description="Photograph each real panorama of the library (random yaw, pitch 0-45°, "
                                   "FOV 35-75°, auto exposure, white balance, 8-bit sRGB JPEG), estimate the "
                                   "lighting with a prior learnt from every other panorama, and report the "
                                   "diffuse-sphere si-RMSE, the dominant-direction angle and the c0 ratio beside "
                                   "the ambient-only and mean-SH baselines.")
    p.add_argument("--cache", metavar="DIR", help="library cache (default: neucomp lighting fetch's)")
    p.add_argument("--views", type=int, default=16, metavar="N", help="photos per panorama (default 16)")
    p.add_argument("--seed", type=int, default=0, help="seed of the photos (default 0)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="evaluate only these panoramas")
    p.add_argument("--assume-camera", nargs=2, type=float, metavar=("FOV", "PITCH"),
                   help="estimate every photo as if its camera had this vertical FOV and pitch (degrees), as "
                        "when the camera node is left at its defaults (e.g. 47 28.44)")
    p.add_argument("--light-net", metavar="ONNX", default=None,
                   help="also report this light network (e.g. resources/models/light.onnx, the paper's)")
    p.add_argument("--ceilings", action="store_true",
                   help="also report what each kind of knowledge is worth (nets/light_ceilings.py): the true "
                        "lighting with the light's azimuth unknown ('yaw_blind'), the estimate from the photo "
                        "before the phone's processing ('estimate_hdr'), the estimate turned to the true azimuth "
                        "('estimate_turned'), and the estimate with the azimuth given, exactly and within ±20° "
                        "('azimuth_given', 'azimuth_given_20', with an aligned prior fit without the panorama)")
    p.add_argument("--out", default=DEFAULT_EVAL_OUT, metavar="STEM",
                   help=f"write STEM.json and STEM.md (default {DEFAULT_EVAL_OUT})")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    _add_weight(p)
    from .cli import _add_overwrite_shipped
    _add_overwrite_shipped(p)
    return p


def _library(cache):
    """Commercially usable panoramas, one per scene (a scene shipped by two
    packages, ``duplicate_of``, counts once)."""
    from datagen.light_library import library_entries
    return [e for e in library_entries(cache) if e.commercial_ok and not e.duplicate_of]


def _samples(entries, grid, progress, synthetic_weight, panoramas=None):
    """The prior's reduced panoramas: every entry of positive weight, read
    from ``panoramas`` (name → image) when given, else from its file."""
    from .light_prior import panorama_sample, samples_from_files
    weights = {e.name: (1.0 if e.real else synthetic_weight) for e in entries}
    used = [e for e in entries if weights[e.name] > 0]
    if panoramas is not None:
        return [panorama_sample(e.name, panoramas[e.name], grid, weights[e.name]) for e in used]
    return samples_from_files([(e.name, str(e.path)) for e in used], grid, weights, progress=progress)


def _synthetic_weight(args) -> float:
    """``--synthetic-weight``, checked: finite and >= 0 (NaN refused)."""
    from renderer.errors import InputError
    w = args.synthetic_weight
    if not 0.0 <= w < float("inf"):
        raise InputError(f"--synthetic-weight: expected a finite weight >= 0, got {w}")
    return w


def _add_weight(p) -> None:
    p.add_argument("--synthetic-weight", type=float, default=SYNTHETIC_WEIGHT, metavar="W",
                   help=f"weight of a synthetic panorama in the prior, 1 for a real one (default {SYNTHETIC_WEIGHT:g})")


def run_fit(args) -> int:
    """Run ``neucomp lighting fit``."""
    from renderer.sky_grid import SkyGrid
    from .light_prior import fit_prior, save_prior
    weight = _synthetic_weight(args)
    from .cli import _refuse_shipped
    _refuse_shipped(args.out, "--out", "the prior", args.overwrite_shipped)
    entries = _library(args.cache)
    samples = _samples(entries, SkyGrid(), not args.quiet, weight)
    used = {s.name for s in samples}
    entries = [e for e in entries if e.name in used]
    info = {"command": "neucomp lighting fit " + " ".join(sys.argv[3:]) if len(sys.argv) > 3 else
            "neucomp lighting fit",
            "made": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "synthetic_weight": weight,
            "panoramas": [{"name": e.name, "real": e.real, "indoor": e.indoor, "licence": e.licence,
                           "package": e.package, "version": e.version, "weight": s.weight}
                          for e, s in zip(entries, samples)]}
    prior = fit_prior(samples, info=info, aligned=args.aligned)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)      # the default out/ may not exist yet
    path = save_prior(prior, args.out)
    summary = {"prior": str(path), "panoramas": len(samples), "real": sum(e.real for e in entries),
               "synthetic": sum(not e.real for e in entries), "grid": [prior.grid.rows, prior.grid.cols],
               "aligned": prior.aligned,
               "hyper": prior.hyper.as_dict()}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {path}: prior of {len(samples)} panoramas ({summary['real']} real, "
              f"{summary['synthetic']} synthetic)", file=sys.stderr)
    return 0


def run_eval(args) -> int:
    """Run ``neucomp lighting eval``."""
    from renderer.errors import InputError
    from renderer.image_io import read_image
    from renderer.sky_grid import SkyGrid
    from .light_eval import format_markdown, leave_one_out, report
    from .light_prior import Hyper
    weight = _synthetic_weight(args)
    from .cli import _refuse_shipped
    _refuse_shipped(args.out, "--out", "the report", args.overwrite_shipped)
    if not 1 <= args.views <= 10_000:
        raise InputError(f"--views: expected a number of photos from 1 to 10000, got {args.views}")
    entries = _library(args.cache)
    names = [e.name for e in entries if e.real]
    if args.only:
        unknown = sorted(set(args.only) - set(names))
        if unknown:
            raise InputError(f"--only: not a real panorama of the library: {', '.join(unknown)}")
        names = [n for n in names if n in args.only]
    # each panorama is read once: for the prior's samples and, when evaluated, for its photos
    panos = {e.name: read_image(e.path, max_pixels=64_000_000).rgb for e in entries if e.real or weight > 0}
    samples = _samples(entries, SkyGrid(), not args.quiet, weight, panos)
    t0 = time.time()
    net = None
    if args.light_net:
        from .inference import load_model
        net = load_model(args.light_net, "light")
    assumed = tuple(args.assume_camera) if args.assume_camera else None
    if assumed is not None and not (1.0 < assumed[0] < 170.0 and -89.0 < assumed[1] < 89.0):
        raise InputError(f"--assume-camera: FOV must be in (1, 170) and pitch in (-89, 89) degrees, got {assumed}")
    rows = leave_one_out(samples, panos, names, views=args.views, seed=args.seed, light_net=net,
                         assumed_camera=assumed, ceilings=args.ceilings, progress=not args.quiet)
    result = report(rows)
    result["protocol"] = {"views_per_panorama": args.views, "seed": args.seed, "evaluated": names,
                          "synthetic_weight": weight, "hyper": Hyper().as_dict(),
                          "assumed_camera": list(assumed) if assumed else None,
                          "ceilings": bool(args.ceilings),
                          "training_pool": [s.name for s in samples], "seconds": round(time.time() - t0, 1),
                          "command": "neucomp lighting eval " + " ".join(sys.argv[3:])}
    result["rows"] = rows
    stem = Path(args.out)
    stem.parent.mkdir(parents=True, exist_ok=True)
    from renderer.atomic import atomic_write_text
    md = format_markdown(result)
    atomic_write_text(stem.with_suffix(".json"), json.dumps(result, indent=1))
    atomic_write_text(stem.with_suffix(".md"), md + "\n")
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=2))
    else:
        print(md)
    print(f"wrote {stem.with_suffix('.json')} and {stem.with_suffix('.md')}", file=sys.stderr)
    return 0
