"""Training of the four networks (paper §3.6).

Stages, each with Adam (learning rate 1e-4, β = (0.9, 0.999)) and batches of
16 scenes:

========== ============================================ =========================
stage      what learns                                  loss
========== ============================================ =========================
light      light net                                    L1 on the 9 coefficients
shadow     shadow net; true light and true reflection   Laplacian L1 on ``I``
reflection roughness features + reflection net; true    Laplacian L1 on ``I``
           light and true shadow, mask fixed to 1
mask       the roughness net's mask head alone, on      Laplacian L1 on ``M``
           frozen features
e2e        all four, light estimated                    Laplacian L1 on ``I``
all        the five above in this order
========== ============================================ =========================

``real_crops`` (``--real-crops N``) adds N perspective crops of the
dataset's real training panoramas (:mod:`nets.real_crops`, mirrored half
the time) to every light-stage batch; validation stays on the synthetic
validation scenes.

``freeze`` (``--freeze NET ...``) keeps networks out of every stage: an
end-to-end stage with ``--freeze light`` tunes the other three to the light
net's estimates without tuning the light net for the composite (which, in
runs r2–r4, made its coefficients and its real-photo estimates worse).

A run folder holds ``config.json`` (settings, architecture, dataset summary
and every invocation), ``checkpoint.pt`` (all four networks, the stage in
progress with its step and optimiser state, the stages finished; written
atomically every ``checkpoint_every`` steps, at each validation and at the
end of each stage), ``log.csv`` (training and validation losses) and
``loss.png``.  Data order is a function of the seed, the stage and the
epoch, so a run killed at any moment and resumed with ``resume=True``
continues exactly where its last checkpoint stood (Ctrl-C and SIGTERM stop
it at once: the last checkpoint stays, no temporary is left; the log is
written before each checkpoint, so a kill between the two loses no row).  A
run holds the folder's lock (:mod:`renderer.folder_lock`,
``RUN/.neucomp.lock``) throughout, so a second run on it is refused.
Without ``resume`` a run folder with a checkpoint starts the requested
stages from that checkpoint's weights (this is how the stages are chained
one command at a time).

Size: one training loop with its stages, checkpoints, logs and resume, which read and write the same run state.
"""
from __future__ import annotations

import csv
import io
import json
import math
import platform
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from renderer.atomic import atomic_path, atomic_write_text, remove_stale_temporaries
from renderer.errors import InputError
from renderer.folder_lock import folder_lock

from .dataset import Dataset, manifest_summary, open_split
from .layout import NET_NAMES, default_arch
from .losses import coefficient_l1, laplacian_l1
from .models import build_nets
from .pipeline import light_view, predict
from .plot import write_loss_curves

CHECKPOINT_NAME = "checkpoint.pt"
CONFIG_NAME = "config.json"
LOG_NAME = "log.csv"
PLOT_NAME = "loss.png"
CHECKPOINT_FORMAT = 1
LOG_FIELDS = ("time", "stage", "epoch", "step", "train_loss", "val_loss", "seconds")


@dataclass(frozen=True)
class Stage:
    """One training stage: what it trains, what it reads, how long by default."""

    name: str
    description: str
    layers: tuple[str, ...]
    default_epochs: int


STAGES: dict[str, Stage] = {s.name: s for s in [
    Stage("light", "light net against the true SH coefficients (L1)", ("B", "sh"), 40),
    Stage("shadow", "shadow net, with the true lighting and the true reflection",
          ("B", "A", "C", "Sdiffn", "Sdiffd", "R", "I", "sh"), 20),
    Stage("reflection", "roughness features and reflection net, true lighting and shadow, mask fixed to 1",
          ("B", "A", "C", "Rglossy", "SglossyB", "Rspec", "SspecB", "S", "I", "sh"), 20),
    Stage("mask", "mask head of the roughness net on frozen features, against M", ("B", "M"), 10),
    Stage("e2e", "all four networks end to end, lighting estimated",
          ("B", "A", "C", "Sdiffn", "Sdiffd", "Rglossy", "SglossyB", "Rspec", "SspecB", "I"), 20),
]}
STAGE_CHOICES = (*STAGES, "all")


@dataclass
class TrainSettings:
    """Everything a training invocation is asked to do (the CLI's options)."""

    data: str
    stage: str
    out: str
    device: str = "cpu"
    resume: bool = False
    epochs: int | None = None        #: per stage; None = each stage's default
    max_steps: int | None = None     #: per stage cap
    batch_size: int = 16
    lr: float = 1e-4
    seed: int = 0
    val_every: int | None = None     #: steps; None = once per epoch
    val_batches: int | None = None   #: None = the whole validation split
    checkpoint_every: int = 50
    log_every: int = 10
    limit: int | None = None         #: use only the first scenes of each split
    threads: int | None = None
    progress: bool = True
    freeze: tuple[str, ...] = ()     #: networks no stage changes (their weights stay as loaded)
    real_crops: int = 0              #: real-panorama crops added to each light-stage batch (nets.real_crops)


@dataclass
class StageResult:
    """How one stage went: optimiser steps done, last losses, wall time (s)."""

    stage: str
    steps: int
    train_loss: float | None
    val_loss: float | None
    seconds: float


@dataclass
class TrainResult:
    """What :func:`train` did: the run folder, the stages trained, a closing message."""

    run: str
    stages: list[StageResult] = field(default_factory=list)
    message: str = ""


def stage_plan(stage: str) -> list[str]:
    """The stages a ``--stage`` value runs, in order."""
    if stage == "all":
        return list(STAGES)
    if stage not in STAGES:
        raise InputError(f"unknown stage {stage!r}: choose one of {', '.join(STAGE_CHOICES)}")
    return [stage]


def stage_parameters(nets: torch.nn.ModuleDict, stage: str, freeze: tuple[str, ...] = ()) -> list[torch.nn.Parameter]:
    """The parameters a stage trains, less those of the networks in ``freeze``.

    Raises
    ------
    InputError
        ``freeze`` names an unknown network, or leaves the stage nothing to train.
    """
    unknown = [f for f in freeze if f not in NET_NAMES]
    if unknown:
        raise InputError(f"--freeze {unknown[0]!r}: not a network (choose from {', '.join(NET_NAMES)})")
    frozen = {id(p) for f in freeze for p in nets[f].parameters()}
    params = [p for p in _stage_parameters(nets, stage) if id(p) not in frozen]
    if not params:
        raise InputError(f"stage {stage!r} trains only {'/'.join(freeze)}, which --freeze keeps fixed: "
                         f"nothing to train")
    return params


def _stage_parameters(nets: torch.nn.ModuleDict, stage: str) -> list[torch.nn.Parameter]:
    if stage == "light":
        return list(nets["light"].parameters())
    if stage == "shadow":
        return list(nets["shadow"].parameters())
    if stage == "reflection":
        return list(nets["roughness"].backbone.parameters()) + list(nets["reflection"].parameters())
    if stage == "mask":
        return list(nets["roughness"].mask_head.parameters())
    if stage == "e2e":
        return list(nets.parameters())
    raise InputError(f"unknown stage {stage!r}")


def stage_loss(nets: torch.nn.ModuleDict, batch: dict, stage: str) -> torch.Tensor:
    """The loss of one batch in one stage (module docstring)."""
    if stage == "light":
        return coefficient_l1(nets["light"](light_view(batch["B"], nets["light"].input_size)), batch["sh"])
    if stage == "shadow":
        return laplacian_l1(predict(nets, batch, light="gt", shadow="net", reflection="gt")["I"], batch["I"])
    if stage == "reflection":
        out = predict(nets, batch, light="gt", shadow="gt", reflection="net", use_mask=False)
        return laplacian_l1(out["I"], batch["I"])
    if stage == "mask":
        with torch.no_grad():
            f = nets["roughness"].features(batch["B"])
        return laplacian_l1(nets["roughness"].mask(f), batch["M"])
    if stage == "e2e":
        return laplacian_l1(predict(nets, batch, light="net", shadow="net", reflection="net")["I"], batch["I"])
    raise InputError(f"unknown stage {stage!r}")


def to_tensors(batch: dict[str, np.ndarray], device: str) -> dict[str, torch.Tensor]:
    """numpy batch → float32 tensors on ``device``."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}


def epoch_order(seed: int, stage: str, epoch: int, n: int) -> np.ndarray:
    """The scene order of one epoch: a function of seed, stage and epoch only."""
    rng = np.random.default_rng([seed, list(STAGES).index(stage), epoch])
    return rng.permutation(n)


# ------------------------------------------------------------------ run files

def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint; InputError naming the file when it is not one."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputError(f"{path} does not exist (train first: "
                         f"neucomp train --data DIR --stage all --out RUN)") from None
    except Exception as exc:  # pickle, zip and torch errors
        raise InputError(f"{path} is not a readable Neucomp checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT or "nets" not in ckpt:
        raise InputError(f"{path} is not a Neucomp checkpoint of format {CHECKPOINT_FORMAT}")
    return ckpt


def nets_from_checkpoint(ckpt: dict, where: str) -> torch.nn.ModuleDict:
    """Build the networks of a checkpoint and load its weights."""
    try:
        nets = build_nets(ckpt["arch"])
        nets.load_state_dict(ckpt["nets"])
    except (ValueError, RuntimeError, KeyError) as exc:
        raise InputError(f"{where}: the weights do not fit the architecture it records ({exc})") from None
    return nets


def _save_checkpoint(path: Path, ckpt: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(ckpt, tmp)


def read_log(path: Path) -> list[dict[str, str]]:
    """Rows of a run's ``log.csv`` (empty when there is none)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return list(csv.DictReader(fh))
    except FileNotFoundError:
        return []


def _write_log(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LOG_FIELDS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


class _Log:
    """The CSV log and its picture, rewritten atomically (a run logs a few
    thousand rows at most)."""

    def __init__(self, folder: Path, keep: Callable[[dict], bool]):
        self.path, self.plot = folder / LOG_NAME, folder / PLOT_NAME
        self.rows = [r for r in read_log(self.path) if keep(r)]
        _write_log(self.path, self.rows)

    def add(self, **row) -> None:
        row.setdefault("time", time.strftime("%Y-%m-%dT%H:%M:%S"))
        self.rows.append({k: ("" if row.get(k) is None else row[k]) for k in LOG_FIELDS})

    def flush(self) -> None:
        _write_log(self.path, self.rows)
        write_loss_curves(self.plot, self.rows)


def _write_config(folder: Path, settings: TrainSettings, arch: dict, datasets: dict[str, Dataset]) -> None:
    path = folder / CONFIG_NAME
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(config, dict):
            config = {}
    except (OSError, ValueError):
        config = {}
    train = datasets["train"]
    config.update({
        "arch": arch,
        "data": str(Path(settings.data).resolve()),
        "dataset": manifest_summary(train.manifest),
        "resolution": list(train.size),
        "optimiser": {"name": "Adam", "lr": settings.lr, "betas": [0.9, 0.999]},
        "batch_size": settings.batch_size,
        "seed": settings.seed,
        "stages": {k: {"description": s.description, "default_epochs": s.default_epochs} for k, s in STAGES.items()},
        "torch_version": torch.__version__,
    })
    config.setdefault("invocations", []).append(
        {"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "host": platform.node(), **asdict(settings)})
    atomic_write_text(path, json.dumps(config, indent=2, default=str))


# ------------------------------------------------------------------ training

def train(settings: TrainSettings, *, on_step: Callable[[str, int, float], None] | None = None) -> TrainResult:
    """Run the stages of ``settings.stage`` (module docstring).

    Parameters
    ----------
    settings : TrainSettings
    on_step : callable, optional
        Called as ``on_step(stage, step, loss)`` after every optimiser step
        (step counted from 1 within the stage); an exception raised there
        stops training like a kill does (the last checkpoint stays).

    Returns
    -------
    TrainResult

    Raises
    ------
    InputError
        Bad dataset, bad run folder or checkpoint, or options out of range.
    renderer.folder_lock.FolderLockedError
        (an InputError) another run is training into the same folder: the
        folder's lock (:func:`renderer.folder_lock.folder_lock`) is held for
        the whole run.
    KeyboardInterrupt
        Ctrl-C (or :class:`app.cli.Terminated`, SIGTERM) stops training at
        once; the last checkpoint stays, no temporary file is left, and the
        same command with ``resume=True`` continues from it.
    """
    s = settings
    plan = stage_plan(s.stage)
    for name, v in (("batch size", s.batch_size), ("checkpoint interval", s.checkpoint_every),
                    ("log interval", s.log_every)):
        if v < 1:
            raise InputError(f"{name} must be at least 1, got {v}")
    if s.epochs is not None and s.epochs < 1 or s.max_steps is not None and s.max_steps < 1:
        raise InputError("--epochs and --max-steps must be at least 1")
    if s.real_crops < 0:
        raise InputError(f"--real-crops must be 0 or more, got {s.real_crops}")
    if not re.fullmatch(r"cpu|cuda(:\d+)?", s.device):
        raise InputError(f"--device {s.device!r}: choose cpu or cuda (or cuda:N)")
    if s.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"--device {s.device}: this torch build or machine has no CUDA device")
    if s.threads:
        torch.set_num_threads(s.threads)
    folder = Path(s.out)
    folder.mkdir(parents=True, exist_ok=True)
    # One run per folder: a second 'neucomp train' on it (a resume started
    # while the stopped run still writes its checkpoint) is refused.
    with folder_lock(folder, "neucomp train"):
        return _train_locked(s, plan, folder, on_step)


def _train_locked(s: TrainSettings, plan: list[str], folder: Path, on_step) -> TrainResult:
    ckpt_path = folder / CHECKPOINT_NAME
    # A run killed while writing a checkpoint left its (possibly 0-byte)
    # temporary; only unlocked ones of atomic_path's naming are removed.
    remove_stale_temporaries(folder)

    ckpt = load_checkpoint(ckpt_path) if ckpt_path.exists() else None
    result = TrainResult(run=str(folder))
    if ckpt is not None:
        nets = nets_from_checkpoint(ckpt, str(ckpt_path))
        arch = ckpt["arch"]
    else:
        torch.manual_seed(s.seed)
        arch = default_arch()
        nets = build_nets(arch)
    for name in plan:                       # a bad --freeze fails before any data is read
        stage_parameters(nets, name, tuple(s.freeze))
    current = None
    done: list[str] = []
    if s.resume and ckpt is not None:
        if ckpt.get("plan_name") != s.stage:
            raise InputError(f"{ckpt_path} records the run '--stage {ckpt.get('plan_name')}'; resume it with that "
                             f"stage, or start '--stage {s.stage}' without --resume (it starts from these weights)")
        done = list(ckpt.get("done", []))
        current = ckpt.get("current")
        if current is None and len(done) == len(plan):
            result.message = f"nothing to resume: {folder} has finished '--stage {s.stage}'"
            return result
    elif ckpt is not None and ckpt.get("current"):
        print(f"note: {ckpt_path} holds an unfinished stage '{ckpt['current']['stage']}' "
              f"(step {ckpt['current']['step']}); starting '--stage {s.stage}' from its weights "
              f"(use --resume to continue it instead)")

    datasets = {"train": open_split(s.data, "train", progress=s.progress, limit=s.limit)}
    try:
        datasets["val"] = open_split(s.data, "val", progress=s.progress, limit=s.limit)
    except InputError as exc:
        if "has no scenes" not in str(exc):
            raise
        print(f"note: {exc}; training without validation")
    _write_config(folder, s, arch, datasets)
    nets.to(s.device)
    real_bank = None
    if s.real_crops and "light" in plan:
        from .real_crops import build_bank, training_panoramas
        real_bank = build_bank(training_panoramas(datasets["train"].manifest.raw),
                               size=nets["light"].input_size, progress=s.progress)

    def keep(row: dict) -> bool:
        # Drop what was logged after the checkpoint we resume from (a kill
        # after the last checkpoint): those steps are trained again.
        if current is None or row.get("stage") != current["stage"]:
            return True
        try:
            return int(row.get("step") or 0) <= int(current["step"])
        except ValueError:
            return True

    log = _Log(folder, keep)
    base = {"format": CHECKPOINT_FORMAT, "arch": arch, "plan_name": s.stage, "seed": s.seed}
    for name in plan:
        if name in done:
            continue
        start = current if (current is not None and current["stage"] == name) else None
        bank = real_bank if name == "light" else None
        stage_result = _train_stage(nets, name, datasets, s, log, ckpt_path, base, done, start, on_step, bank)
        result.stages.append(stage_result)
        done.append(name)
        current = None
        _save_checkpoint(ckpt_path, {**base, "nets": nets.state_dict(), "done": list(done), "current": None})
    log.flush()
    result.message = f"finished '--stage {s.stage}' in {folder}"
    return result


def _train_stage(nets, name: str, datasets: dict[str, Dataset], s: TrainSettings, log: _Log, ckpt_path: Path,
                 base: dict, done: list[str], start: dict | None, on_step, bank=None) -> StageResult:
    stage = STAGES[name]
    data = datasets["train"]
    n = len(data)
    batch = min(s.batch_size, n)
    per_epoch = max(1, n // batch)
    epochs = s.epochs or stage.default_epochs
    total = epochs * per_epoch if s.max_steps is None else min(epochs * per_epoch, s.max_steps)
    val_every = s.val_every or per_epoch
    params = stage_parameters(nets, name, tuple(s.freeze))
    for p in nets.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=s.lr, betas=(0.9, 0.999))
    step, best = 0, None
    if start is not None:
        opt.load_state_dict(start["optimizer"])
        step, best = int(start["step"]), start.get("best_val")

    def checkpoint() -> None:
        _save_checkpoint(ckpt_path, {**base, "nets": nets.state_dict(), "done": list(done),
                                     "current": {"stage": name, "step": step, "optimizer": opt.state_dict(),
                                                 "best_val": best}})

    bar = None
    if s.progress:
        from tqdm import tqdm
        trained = sum(p.numel() for p in params)
        bar = tqdm(total=total, initial=step, desc=f"{name} ({trained / 1e6:.2f}M params)",
                   unit="step", dynamic_ncols=True)
    t0, running, last_train, last_val = time.perf_counter(), [], None, None
    nets.train()
    try:
        while step < total:
            epoch, pos = divmod(step, per_epoch)
            order = epoch_order(s.seed, name, epoch, n)
            idx = order[pos * batch:(pos + 1) * batch]
            tensors = to_tensors(data.batch(idx, stage.layers), s.device)
            if bank is not None:
                tensors = _with_real_crops(tensors, bank, nets["light"].input_size, s,
                                           np.random.default_rng([s.seed, list(STAGES).index(name), epoch, pos, 1]))
            loss = stage_loss(nets, tensors, name)
            if not torch.isfinite(loss):
                raise InputError(f"stage {name}: the loss became {loss.item()} at step {step + 1}; "
                                 f"check the dataset's values (a scene with NaN or huge layers?)")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            value = float(loss.item())
            running.append(value)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{value:.4g}", val="-" if last_val is None else f"{last_val:.4g}")
            if on_step is not None:
                on_step(name, step, value)
            if step % s.log_every == 0 or step == total:
                last_train = float(np.mean(running))
                log.add(stage=name, epoch=epoch, step=step, train_loss=f"{last_train:.6g}",
                        seconds=f"{time.perf_counter() - t0:.1f}")
                running = []
            validate = "val" in datasets and (step % val_every == 0 or step == total)
            if validate:
                last_val = evaluate_loss(nets, datasets["val"], name, s)
                best = last_val if best is None else min(best, last_val)
                log.add(stage=name, epoch=epoch, step=step, val_loss=f"{last_val:.6g}",
                        seconds=f"{time.perf_counter() - t0:.1f}")
                if bar is not None:
                    bar.set_postfix(loss=f"{value:.4g}", val=f"{last_val:.4g}")
                nets.train()
            if validate or step % s.checkpoint_every == 0 or step == total:
                # The log first: a kill between the two leaves rows past the
                # checkpoint, which a resume drops and logs again (the other
                # way round, the rows up to the checkpoint would be lost).
                log.flush()
                checkpoint()
    finally:
        if bar is not None:
            bar.close()
    return StageResult(name, step, last_train, last_val, time.perf_counter() - t0)


def _with_real_crops(tensors: dict, bank, size: int, s: TrainSettings, rng: np.random.Generator) -> dict:
    """A light-stage batch with ``s.real_crops`` crops of ``bank`` appended
    (``B`` as the light net's ``size``² view, ``sh``)."""
    views, sh = bank.draw(rng, s.real_crops)
    if views.shape[-1] != size:
        raise InputError(f"--real-crops: the crops are {views.shape[-1]} px but the light net takes {size} px")
    return {"B": torch.cat([light_view(tensors["B"], size), torch.from_numpy(views).to(s.device)]),
            "sh": torch.cat([tensors["sh"], torch.from_numpy(sh).to(s.device)])}


def evaluate_loss(nets, data: Dataset, stage: str, s: TrainSettings) -> float:
    """Mean stage loss over (the first ``s.val_batches`` batches of) a split, no gradients."""
    nets.eval()
    batch = min(s.batch_size, len(data))
    count = math.ceil(len(data) / batch)
    if s.val_batches:
        count = min(count, s.val_batches)
    total, weight = 0.0, 0
    with torch.no_grad():
        for k in range(count):
            idx = np.arange(k * batch, min(len(data), (k + 1) * batch))
            loss = stage_loss(nets, to_tensors(data.batch(idx, STAGES[stage].layers), s.device), stage)
            total += float(loss.item()) * len(idx)
            weight += len(idx)
    return total / max(weight, 1)
