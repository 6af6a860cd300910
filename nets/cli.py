"""``neucomp train``, ``neucomp eval`` and ``neucomp export`` (wired into
:mod:`app.cli`).  Imports nothing heavy at load time: the parser is built for
every ``neucomp`` command, and only ``train`` and ``export`` import torch.

Each ``run_*`` returns the exit status (0 on success); bad input raises
:class:`renderer.errors.InputError`, which the caller turns into a message
and status 2.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re

from renderer.arg_types import float_range, int_range

from .layout import NET_NAMES

STAGE_CHOICES = ("light", "shadow", "reflection", "mask", "e2e", "all")
#: where ``neucomp export`` writes by default (never the shipped models' folder)
DEFAULT_EXPORT_OUT = os.path.join("out", "models")
#: the stem of ``neucomp eval``'s report by default: out/eval-<split>.json and .md
DEFAULT_EVAL_OUT = os.path.join("out", "eval-{split}")

log = logging.getLogger("neucomp.nets")


#: the largest count any option takes (epochs, steps, batch size, scenes ...).
MAX_COUNT = 10_000_000
#: the largest learning rate accepted (Adam's useful range is far below).
MAX_LR = 10.0

_positive = int_range(1, MAX_COUNT)
_non_negative = int_range(0, MAX_COUNT)
_seed = int_range(0, 2 ** 32 - 1)
_learning_rate = float_range(0.0, MAX_LR, lo_open=True)


def _device(text: str) -> str:
    """A torch device name: ``cpu``, ``cuda`` or ``cuda:N`` (argparse ``type``).

    Parameters
    ----------
    text : str
        The argument.

    Returns
    -------
    str

    Raises
    ------
    argparse.ArgumentTypeError
    """
    if not re.fullmatch(r"cpu|cuda(:\d{1,3})?", text):
        raise argparse.ArgumentTypeError(f"choose cpu or cuda (or cuda:N), got {text[:40]!r}")
    return text


def _default_models() -> str:
    from resources import SHIPPED_MODELS_DIR
    return str(SHIPPED_MODELS_DIR)


def _refuse_shipped(path: str, option: str, what: str, allowed: bool) -> None:
    """An InputError when ``path`` is inside the shipped resources and
    ``--overwrite-shipped`` was not given."""
    from resources import is_shipped
    if allowed or not is_shipped(path):
        return
    from renderer.errors import InputError
    raise InputError(f"{option} {path}: is inside Neucomp's shipped resources; {what} would overwrite the shipped "
                     "files: give another folder, or --overwrite-shipped to replace them on purpose")


def _add_overwrite_shipped(p) -> None:
    p.add_argument("--overwrite-shipped", action="store_true",
                   help="allow writing into the shipped resources/models (replacing the bundled files)")


def add_train_arguments(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` subcommand."""
    p = subparsers.add_parser(
        "train", help="train the networks on a dataset (paper 3.6)",
        description="Train the light, roughness, shadow and reflection networks in stages (light; shadow; "
                    "reflection; mask; e2e; or all five in order). A run folder keeps config.json, checkpoint.pt, "
                    "log.csv and loss.png; a killed run continues with the same command plus --resume.")
    p.add_argument("--data", required=True, metavar="DIR", help="dataset folder (neucomp datagen)")
    p.add_argument("--stage", required=True, choices=STAGE_CHOICES, help="what to train")
    p.add_argument("--out", required=True, metavar="RUN", help="run folder (created if missing)")
    p.add_argument("--device", type=_device, default="cpu", help="torch device: cpu or cuda (default cpu)")
    p.add_argument("--resume", action="store_true", help="continue the run's checkpoint where it stopped")
    p.add_argument("--epochs", type=_positive, metavar="N", help="epochs per stage (default: each stage's own)")
    p.add_argument("--max-steps", type=_positive, metavar="N", help="at most N optimiser steps per stage")
    p.add_argument("--batch-size", type=_positive, default=16, metavar="N", help="scenes per batch (default 16)")
    p.add_argument("--lr", type=_learning_rate, default=1e-4, help="Adam learning rate (default 1e-4)")
    p.add_argument("--seed", type=_seed, default=0, help="initial weights and data order (default 0)")
    p.add_argument("--val-every", type=_positive, metavar="STEPS", help="validate every STEPS (default: each epoch)")
    p.add_argument("--val-batches", type=_positive, metavar="N", help="validate on at most N batches (default all)")
    p.add_argument("--checkpoint-every", type=_positive, default=50, metavar="STEPS",
                   help="write the checkpoint every STEPS (default 50; also at each validation)")
    p.add_argument("--limit", type=_positive, metavar="N", help="use only the first N scenes of each split")
    p.add_argument("--threads", type=_positive, metavar="N", help="torch CPU threads (default: torch's choice)")
    p.add_argument("--freeze", nargs="+", default=(), choices=NET_NAMES, metavar="NET",
                   help="networks to keep fixed in every stage, e.g. '--stage e2e --freeze light' "
                        f"({', '.join(NET_NAMES)})")
    p.add_argument("--real-crops", type=_non_negative, default=0, metavar="N",
                   help="add N crops of the dataset's real training panoramas to every light-stage batch "
                        "(default 0)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    return p


def run_train(args) -> int:
    """Run ``neucomp train``."""
    from .train import TrainSettings, train
    settings = TrainSettings(data=args.data, stage=args.stage, out=args.out, device=args.device,
                             resume=args.resume, epochs=args.epochs, max_steps=args.max_steps,
                             batch_size=args.batch_size, lr=args.lr, seed=args.seed, val_every=args.val_every,
                             val_batches=args.val_batches, checkpoint_every=args.checkpoint_every,
                             limit=args.limit, threads=args.threads, progress=not args.quiet,
                             freeze=tuple(args.freeze), real_crops=args.real_crops)
    result = train(settings)
    for st in result.stages:
        val = "-" if st.val_loss is None else f"{st.val_loss:.5g}"
        train_loss = "-" if st.train_loss is None else f"{st.train_loss:.5g}"
        print(f"{st.stage}: {st.steps} steps, train loss {train_loss}, validation loss {val}, {st.seconds:.0f} s")
    print(result.message)
    return 0


def add_eval_arguments(subparsers) -> argparse.ArgumentParser:
    """Add the ``eval`` subcommand."""
    p = subparsers.add_parser(
        "eval", help="evaluate the ONNX networks (paper Table 2, light estimation)",
        description="Paper Table 2 on a dataset split (all effects, raw shadow, raw reflection: L1 and L2 of I), "
                    "the light net's coefficient and diffuse-sphere errors, and the real-photo check on held-out "
                    "panoramas beside an ambient-only baseline. Runs the ONNX files with onnxruntime.")
    p.add_argument("--data", required=True, metavar="DIR", help="dataset folder")
    p.add_argument("--split", default="test", choices=("test", "val", "train"), help="split (default test)")
    p.add_argument("--models", default=None, metavar="DIR", help="folder of the ONNX files (default resources/models)")
    p.add_argument("--out", default=None, metavar="STEM",
                   help=f"write STEM.json and STEM.md (default {DEFAULT_EVAL_OUT.replace('{split}', '<split>')})")
    p.add_argument("--panoramas", nargs="+", metavar="FILE",
                   help="panoramas for the real-photo check (default: the dataset's held-out ones)")
    p.add_argument("--batch-size", type=_positive, default=8, metavar="N", help="scenes per call (default 8)")
    p.add_argument("--limit", type=_positive, metavar="N", help="only the first N scenes of the split")
    p.add_argument("--embed", action="store_true", help="also store the figures in each model's metadata "
                   "(the shipped models only with --overwrite-shipped)")
    _add_overwrite_shipped(p)
    p.add_argument("--json", action="store_true", help="print the JSON instead of the Markdown")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    from datagen.executor import add_executor_arguments
    add_executor_arguments(p, "evaluation shard")
    return p


def run_eval(args) -> int:
    """Run ``neucomp eval``."""
    from .evaluate import check_finite, embed_figures, evaluate, format_markdown, write_report
    models = args.models or _default_models()
    stem = args.out or DEFAULT_EVAL_OUT.format(split=args.split)
    _refuse_shipped(stem, "--out", "the report", args.overwrite_shipped)
    if args.embed:
        _refuse_shipped(models, "--models", "--embed", args.overwrite_shipped)
    from datagen.executor import spec_from_args
    result = evaluate(args.data, models, split=args.split, batch_size=args.batch_size, panoramas=args.panoramas,
                      limit=args.limit, progress=not args.quiet, executor=spec_from_args(args))
    check_finite(result)
    js, md = write_report(result, stem)
    print(json.dumps(result, indent=2, default=float) if args.json else format_markdown(result))
    log.info("wrote %s and %s", js, md)
    if args.embed:
        for path in embed_figures(result, models):
            log.info("stored the figures in %s", path)
    return 0


def add_export_arguments(subparsers) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand."""
    p = subparsers.add_parser(
        "export", help="export a run's networks to ONNX",
        description="Write light.onnx, roughness.onnx, shadow.onnx and reflection.onnx from a run's checkpoint, "
                    "with dynamic height and width where the net allows and SPEC 4 metadata, after checking that "
                    "onnxruntime matches torch to 1e-4.")
    p.add_argument("run", metavar="RUN", help="training run folder")
    p.add_argument("--out", default=DEFAULT_EXPORT_OUT, metavar="DIR",
                   help=f"output folder (default {DEFAULT_EXPORT_OUT}; the shipped resources/models only with "
                        "--overwrite-shipped)")
    p.add_argument("--eval", dest="evaluation", metavar="FILE", help="evaluation JSON to store in the metadata")
    p.add_argument("--nets", nargs="+", choices=NET_NAMES,
                   help="export only these networks")
    p.add_argument("--no-real-inputs", action="store_true", help="check parity on random inputs only")
    _add_overwrite_shipped(p)
    return p


def run_export(args) -> int:
    """Run ``neucomp export``."""
    from .export import export_run
    from .layout import NET_NAMES
    out = args.out or DEFAULT_EXPORT_OUT
    _refuse_shipped(out, "--out", "exporting", args.overwrite_shipped)
    report = export_run(args.run, out, evaluation=args.evaluation, names=args.nets or NET_NAMES,
                        real_inputs=not args.no_real_inputs)
    for kind, r in report.items():
        inputs = "random and dataset inputs" if r["real_inputs"] else "random inputs"
        print(f"{kind}: {r['path']} (torch vs onnxruntime max |diff| {r['parity_max_abs_error']:.2e} on {inputs})")
    return 0
