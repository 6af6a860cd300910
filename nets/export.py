"""ONNX export of a training run's networks (SPEC §4) with a parity check.

``export_run(RUN, OUT)`` writes ``light.onnx``, ``roughness.onnx``,
``shadow.onnx`` and ``reflection.onnx`` (names, shapes and meaning in
:data:`nets.layout.NET_SPECS`): the batch axis is dynamic everywhere, height
and width are dynamic for the fully convolutional three, and the light net
takes 128×128.  Before a file replaces an older one, onnxruntime's outputs are
compared with torch's on random inputs at several sizes (and on dataset
inputs when the run's dataset is at hand); a difference over
:data:`PARITY_TOLERANCE` stops the export with the figures.
"""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import torch

from renderer.atomic import atomic_path
from renderer.errors import InputError

from .layout import FEATURE_CHANNELS, LIGHT_SIZE, NET_NAMES, NET_SPECS
from .model_files import update_metadata

PARITY_TOLERANCE = 1e-4
OPSET = 17
#: (height, width) of the random parity inputs of the fully convolutional nets.
PARITY_SIZES = ((128, 228), (77, 100))


class _Export(torch.nn.Module):
    """A network with the call signature of its ONNX file."""

    def __init__(self, kind: str, net: torch.nn.Module):
        super().__init__()
        self.kind, self.net = kind, net

    def forward(self, *args):
        return self.net(*args)


def random_inputs(kind: str, height: int, width: int, batch: int = 1, seed: int = 0) -> dict[str, np.ndarray]:
    """Plausible random inputs of one network (NCHW float32): positive
    photos, shadow shares in [0, 0.2], signed reflections and features."""
    rng = np.random.default_rng(seed)
    out = {}
    for t in NET_SPECS[kind].inputs:
        if not t.spatial:
            continue
        h, w = (t.size, t.size) if t.size else (height, width)
        shape = (batch, t.channels, h, w)
        if t.name == "B":
            out[t.name] = rng.uniform(0.02, 1.5, shape)
        elif t.name == "shadow_inputs":
            out[t.name] = rng.uniform(0.0, 0.2, shape)
        else:
            out[t.name] = rng.normal(0.0, 0.3, shape)
    return {k: v.astype(np.float32) for k, v in out.items()}


def _torch_outputs(module: torch.nn.Module, kind: str, feeds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    args = [torch.from_numpy(feeds[t.name]) for t in NET_SPECS[kind].inputs]
    with torch.no_grad():
        out = module(*args)
    out = out if isinstance(out, tuple) else (out,)
    return {t.name: o.numpy() for t, o in zip(NET_SPECS[kind].outputs, out)}


def parity(module: torch.nn.Module, kind: str, onnx_path: str, extra: list[dict] | None = None) -> float:
    """Largest |torch − onnxruntime| over the parity inputs (and ``extra`` feeds)."""
    import onnxruntime as ort
    options = ort.SessionOptions()
    # Torch runs between the onnxruntime calls here: idle-spinning threads would slow it down.
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    session = ort.InferenceSession(onnx_path, options, providers=["CPUExecutionProvider"])
    feeds_list = [random_inputs(kind, h, w, batch=1 + k % 2, seed=k) for k, (h, w) in enumerate(PARITY_SIZES)]
    feeds_list += extra or []
    worst = 0.0
    for feeds in feeds_list:
        ref = _torch_outputs(module, kind, feeds)
        got = dict(zip([t.name for t in NET_SPECS[kind].outputs],
                       session.run([t.name for t in NET_SPECS[kind].outputs], feeds)))
        for name, r in ref.items():
            if got[name].shape != r.shape:
                raise InputError(f"{onnx_path}: output {name} has shape {got[name].shape} in onnxruntime, "
                                 f"{r.shape} in torch")
            worst = max(worst, float(np.abs(got[name] - r).max()))
    return worst


def export_net(net: torch.nn.Module, kind: str, path: str | os.PathLike, metadata: dict,
               extra_feeds: list[dict] | None = None) -> float:
    """Export one network to ``path`` (atomically) and return its parity error.

    Raises
    ------
    InputError
        torch and onnxruntime differ by more than :data:`PARITY_TOLERANCE`
        (nothing is written then).
    """
    spec = NET_SPECS[kind]
    module = _Export(kind, net).eval()
    example = random_inputs(kind, 128, 228)
    args = tuple(torch.from_numpy(example[t.name]) for t in spec.inputs)
    dynamic = {}
    for t in (*spec.inputs, *spec.outputs):
        axes = {0: "batch"}
        if t.spatial and t.size is None:
            axes.update({2: "height", 3: "width"})
        dynamic[t.name] = axes
    target = Path(path)
    with atomic_path(target) as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
            torch.onnx.export(module, args, str(tmp), dynamo=False, input_names=[t.name for t in spec.inputs],
                              output_names=[t.name for t in spec.outputs], dynamic_axes=dynamic,
                              opset_version=OPSET, do_constant_folding=True)
        err = parity(module, kind, str(tmp), extra_feeds)
        if not err <= PARITY_TOLERANCE:
            raise InputError(f"export of the {kind} network: onnxruntime differs from torch by {err:.3g} "
                             f"(tolerance {PARITY_TOLERANCE:g}); {target} was not written")
        update_metadata(tmp, {**metadata, "parity_max_abs_error": f"{err:.3g}"})
    return err


def layout_metadata(kind: str) -> dict:
    """The ``input_layout`` record of a network."""
    spec = NET_SPECS[kind]
    return {"layout": "NCHW", "dtype": "float32", "colour": "linear light, row 0 at the top",
            "inputs": [{"name": t.name, "shape": t.shape_text(), "meaning": t.meaning} for t in spec.inputs],
            "outputs": [{"name": t.name, "shape": t.shape_text(), "meaning": t.meaning} for t in spec.outputs]}


def dataset_feeds(nets: torch.nn.ModuleDict, data_dir: str, count: int = 4) -> dict[str, list[dict]]:
    """Parity feeds of every network from real dataset scenes (validation
    split, else test, else train), with the scenes' true lighting."""
    from .dataset import open_split
    from .net_inputs import reflection_inputs, shadow_inputs
    from .pipeline import light_view
    data = None
    for split in ("val", "test", "train"):
        try:
            data = open_split(data_dir, split, progress=False)
            break
        except InputError:
            continue
    if data is None:
        return {}
    idx = np.arange(min(count, len(data)))
    b = data.batch(idx, ["B", "Sdiffn", "Sdiffd", "Rglossy", "SglossyB", "Rspec", "SspecB", "sh"])
    with torch.no_grad():
        bt = torch.from_numpy(b["B"])
        _, f = nets["roughness"](bt)
        lv = light_view(bt, LIGHT_SIZE).numpy()
    glossy, spec = reflection_inputs(b["Rglossy"], b["SglossyB"], b["Rspec"], b["SspecB"], b["sh"])
    feeds = {"light": {"B": lv}, "roughness": {"B": b["B"]},
             "shadow": {"B": b["B"], "shadow_inputs": shadow_inputs(b["Sdiffn"], b["Sdiffd"], b["sh"])},
             "reflection": {"F": f.numpy(), "refl_glossy": glossy, "refl_spec": spec}}
    return {k: [{n: np.asarray(a, np.float32) for n, a in v.items()}] for k, v in feeds.items()}


def export_run(run: str | os.PathLike, out_dir: str | os.PathLike, *, evaluation: str | os.PathLike | None = None,
               names=NET_NAMES, real_inputs: bool = True) -> dict:
    """Export the networks of a training run.

    Parameters
    ----------
    run : the run folder (``checkpoint.pt``, ``config.json``).
    out_dir : where the ``.onnx`` files go (created if missing).
    evaluation : optional ``neucomp eval`` JSON whose figures go into the metadata.
    names : the networks to export.
    real_inputs : also check parity on the run's dataset when it is readable.

    Returns
    -------
    dict: network → {"path", "parity_max_abs_error"}.
    """
    from .train import CHECKPOINT_NAME, CONFIG_NAME, load_checkpoint, nets_from_checkpoint
    folder = Path(run)
    ckpt_path = folder / CHECKPOINT_NAME
    ckpt = load_checkpoint(ckpt_path)
    nets = nets_from_checkpoint(ckpt, str(ckpt_path)).eval()
    try:
        config = json.loads((folder / CONFIG_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        config = {}
    figures = "not evaluated yet: run 'neucomp eval --data DIR --split test --models DIR --embed'"
    if evaluation is not None:
        try:
            figures = json.loads(Path(evaluation).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"evaluation file {evaluation} is not readable JSON ({exc})") from None
    extra: dict[str, list[dict]] = {}
    if real_inputs and config.get("data") and Path(config["data"]).is_dir():
        extra = dataset_feeds(nets, config["data"])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arch = ckpt["arch"]
    training = {"stages_done": ckpt.get("done", []), "plan": ckpt.get("plan_name"), "seed": ckpt.get("seed"),
                "optimiser": config.get("optimiser"), "batch_size": config.get("batch_size"),
                "unfinished_stage": (ckpt.get("current") or {}).get("stage"),
                "torch_version": torch.__version__, "run": str(folder.resolve())}
    report = {}
    for kind in names:
        if kind not in NET_SPECS:
            raise InputError(f"unknown network {kind!r}: choose from {', '.join(NET_NAMES)}")
        meta = {"neucomp_model": kind, "neucomp_format": "1", "input_layout": layout_metadata(kind),
                "normalisation": NET_SPECS[kind].normalisation,
                "architecture": {"net": arch[kind], "feature_channels": arch.get("feature_channels", FEATURE_CHANNELS)},
                "training_data": config.get("dataset", "unknown (the run has no config.json)"),
                "training": training, "evaluation": figures}
        path = out / NET_SPECS[kind].file_name
        err = export_net(nets[kind], kind, path, meta, extra.get(kind))
        report[kind] = {"path": str(path), "parity_max_abs_error": err, "real_inputs": kind in extra}
    return report
