"""Evaluation of the shipped ONNX networks: paper Table 2 and the light net.

Runs the files the app runs (onnxruntime, :mod:`nets.inference`), never
torch.  On one split of a dataset, per scene, with the lighting the light net
estimates (the full pipeline; the same figures with the true lighting are
reported beside it):

- **all effects**: ``I = B(1 − S)(1 − A) + C·A + R`` with ``S`` from the
  shadow net and ``R = M∘R'`` from the roughness and reflection nets;
- **raw shadow**: the shadow net bypassed, ``S = S_diff`` (Eq. 11);
- **raw refl.**: the roughness and reflection nets bypassed, ``R = R_spec``.

Figures: ``l1`` is the mean over scenes of the mean |I − I_gt| over pixels
and channels; ``l2`` the mean over scenes of the root mean square
difference (the paper's L2 exceeds its L1, which a mean *squared* error of
values below 1 could not).

Light net: mean |c − c_gt| over the 9 coefficients, and the error of a
white diffuse sphere seen along +Y (the photo's viewing direction, SPEC §1)
shaded by :func:`renderer.sh.eval_irradiance`: RMSE, scale-invariant RMSE
(after the best scale of the estimate), and both relative to the RMS of the
true sphere.  The real-photo check does the same on perspective crops of
held-out real panoramas (the crop is the photo, the panorama's windowed SH
its truth), beside the ambient-only baseline: the best constant lighting
for the true sphere.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from renderer.compositing import blend, raw_diffuse_shadow, relight_batched
from renderer.errors import InputError
from renderer.sh import SH_COUNT, eval_irradiance

from .dataset import manifest_summary, open_split
from .inference import NetModel, light_view, load_model
from .layout import LIGHT_SIZE, NET_NAMES, NET_SPECS
from .net_inputs import reflection_inputs, shadow_inputs

ROWS = (("all_effects", "All effects"), ("raw_shadow", "Raw shadow"), ("raw_refl", "Raw refl."))
#: Crops per held-out panorama (yaws evenly spaced) in the real-photo check.
CROPS_PER_PANORAMA = 8
#: Crop camera: the default photo camera (SPEC §1, renderer.camera.PhotoCamera).
CROP_PITCH_DEG, CROP_FOV_DEG = 28.44, 47.0
_SPHERE_PIXELS = 64
_LAYERS = ("B", "A", "C", "Sdiffn", "Sdiffd", "Rglossy", "SglossyB", "Rspec", "SspecB", "I", "sh")


def sphere_normals(pixels: int = _SPHERE_PIXELS) -> np.ndarray:
    """Unit normals of the visible half of a sphere seen along +Y
    (orthographic, ``pixels``² image, pixels inside the disc), (K, 3)."""
    u = (np.arange(pixels) + 0.5) / pixels * 2.0 - 1.0
    x, z = np.meshgrid(u, -u)
    r2 = x * x + z * z
    inside = r2 < 1.0
    return np.stack([x[inside], -np.sqrt(1.0 - r2[inside]), z[inside]], axis=-1)


def light_errors(estimated: np.ndarray, truth: np.ndarray, normals: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per-lighting errors of SH estimates (module docstring).

    Parameters
    ----------
    estimated, truth : (N, 9) float arrays
    normals : (K, 3), default :func:`sphere_normals`

    Returns
    -------
    dict of (N,) float64 arrays: ``coeff_l1``, ``sphere_rmse``,
    ``sphere_si_rmse``, ``sphere_rel_rmse``, ``sphere_rel_si_rmse``, and
    ``brightness_log_ratio``: ln(estimated / true mean radiance ``c_0``) (its
    mean over lightings is the log of the geometric-mean brightness factor;
    mean radiances at or below 1e-12 count as 1e-12).
    """
    n = sphere_normals() if normals is None else normals
    est = eval_irradiance(np.asarray(estimated, np.float64).T, n)   # (K, N)
    tru = eval_irradiance(np.asarray(truth, np.float64).T, n)
    rmse = np.sqrt(np.mean((est - tru) ** 2, axis=0))
    scale = np.sum(est * tru, axis=0) / np.maximum(np.sum(est * est, axis=0), 1e-30)
    si = np.sqrt(np.mean((scale * est - tru) ** 2, axis=0))
    ref = np.maximum(np.sqrt(np.mean(tru * tru, axis=0)), 1e-30)
    c0_est, c0_tru = np.asarray(estimated, np.float64)[:, 0], np.asarray(truth, np.float64)[:, 0]
    log_ratio = np.log(np.maximum(c0_est, 1e-12)) - np.log(np.maximum(c0_tru, 1e-12))
    return {"coeff_l1": np.mean(np.abs(np.asarray(estimated) - np.asarray(truth)), axis=1),
            "brightness_log_ratio": log_ratio,
            "sphere_rmse": rmse, "sphere_si_rmse": si, "sphere_rel_rmse": rmse / ref, "sphere_rel_si_rmse": si / ref}


def ambient_baseline(truth: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
    """The best constant lighting for each true lighting's sphere, (N, 9):
    ``c_0 = mean(E_true) / Y_0`` (a constant radiance L gives E/π = L)."""
    n = sphere_normals() if normals is None else normals
    tru = eval_irradiance(np.asarray(truth, np.float64).T, n)
    out = np.zeros((len(tru.T), SH_COUNT))
    out[:, 0] = tru.mean(axis=0) / 0.282095
    return out


def load_models(models_dir: str | os.PathLike) -> dict[str, NetModel]:
    """The four networks of a models folder (``light.onnx`` ...)."""
    folder = Path(models_dir)
    return {k: load_model(folder / NET_SPECS[k].file_name, k) for k in NET_NAMES}


def _light_batch(model: NetModel, b: np.ndarray) -> np.ndarray:
    views = np.stack([np.moveaxis(light_view(np.moveaxis(x, 0, -1), LIGHT_SIZE), -1, 0) for x in b])
    return model.run(B=views)["sh"].astype(np.float64)


def composites(models: dict[str, NetModel], batch: dict[str, np.ndarray], c: np.ndarray,
               roughness: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The three composites of Table 2 for a batch under lighting ``c`` (N, 9).

    Returns ``{row: (N, 3, H, W)}`` for the rows of :data:`ROWS`.
    """
    b = batch["B"]
    c32 = c.astype(np.float32)
    shin = shadow_inputs(batch["Sdiffn"], batch["Sdiffd"], c32)
    s_net = models["shadow"].run(B=b, shadow_inputs=shin)["S"]
    s_raw = np.stack([raw_diffuse_shadow(batch["Sdiffn"][k], batch["Sdiffd"][k], c32[k]) for k in range(len(b))])
    m, f = roughness if roughness is not None else _roughness(models, b)
    glossy, spec = reflection_inputs(batch["Rglossy"], batch["SglossyB"], batch["Rspec"], batch["SspecB"], c32)
    r_net = m * models["reflection"].run(F=f, refl_glossy=glossy, refl_spec=spec)["R_prime"]
    r_spec = relight_batched(batch["Rspec"], c32)
    colour = relight_batched(batch["C"], c32)
    a = batch["A"]
    return {"all_effects": blend(b, s_net, a, colour, r_net), "raw_shadow": blend(b, s_raw, a, colour, r_net),
            "raw_refl": blend(b, s_net, a, colour, r_spec)}


def _roughness(models, b):
    out = models["roughness"].run(B=b)
    return out["M"], out["F"]


def image_errors(predicted: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-scene ``(l1, l2)``: mean |d| and sqrt(mean d²) over pixels and channels, (N,) each."""
    d = (predicted - truth).reshape(len(truth), -1).astype(np.float64)
    return np.abs(d).mean(axis=1), np.sqrt((d * d).mean(axis=1))


#: Scenes per evaluation shard (one Ray task each, a multiple of the batch size).
SHARD_SCENES = 256


def shard_spans(n: int, batch_size: int, shard_scenes: int = SHARD_SCENES) -> list[tuple[int, int]]:
    """[start, stop) ranges of about ``shard_scenes`` scenes, each a whole number of batches."""
    step = max(1, shard_scenes // batch_size) * batch_size
    return [(a, min(n, a + step)) for a in range(0, n, step)]


def _evaluate_span(models, data, start: int, stop: int, batch_size: int, progress=None) -> dict:
    """Per-scene figures of scenes [start, stop) of a split, batch by batch from ``start``."""
    rows = {mode: {row: [] for row, _ in ROWS} for mode in ("net", "gt")}
    est, gt = [], []
    for b in range(start, stop, batch_size):
        idx = np.arange(b, min(stop, b + batch_size))
        batch = data.batch(idx, _LAYERS)
        c_est = _light_batch(models["light"], batch["B"])
        est.append(c_est)
        gt.append(batch["sh"].astype(np.float64))
        rough = _roughness(models, batch["B"])
        for mode, c in (("net", c_est), ("gt", batch["sh"].astype(np.float64))):
            for row, image in composites(models, batch, c, rough).items():
                rows[mode][row].append(np.stack(image_errors(image, batch["I"]), axis=1))
        if progress is not None:
            progress.update(1)
    return {"est": np.concatenate(est), "gt": np.concatenate(gt),
            "rows": {mode: {row: np.concatenate(v) for row, v in r.items()} for mode, r in rows.items()}}


_SHARD_STATE: dict = {}


def evaluate_shard(shared: dict, span: tuple[int, int]) -> dict:
    """One evaluation shard on a Ray worker (:mod:`datagen.executor`): :func:`_evaluate_span` of ``span``.

    The worker opens the split's cache (which the driver decoded first) and
    loads the networks once per evaluation.
    """
    key = (shared["data"], shared["models"], shared["split"], shared["limit"])
    state = _SHARD_STATE.get("eval")
    if state is None or state[0] != key:
        state = (key, load_models(shared["models"]),
                 open_split(shared["data"], shared["split"], progress=False, limit=shared["limit"]))
        _SHARD_STATE["eval"] = state
    _, models, data = state
    return _evaluate_span(models, data, span[0], span[1], shared["batch_size"])


def evaluate(data_dir: str | os.PathLike, models_dir: str | os.PathLike, *, split: str = "test",
             batch_size: int = 8, panoramas: Sequence[str] | None = None, limit: int | None = None,
             crops: int = CROPS_PER_PANORAMA, progress: bool = True, executor=None,
             shard_scenes: int = SHARD_SCENES) -> dict:
    """The evaluation of the module docstring.

    Parameters
    ----------
    data_dir : dataset folder.
    models_dir : folder with the four ONNX files.
    split : ``test`` (default), ``val`` or ``train``.
    batch_size : scenes per onnxruntime call.
    panoramas : equirectangular panorama files for the real-photo check;
        None takes the dataset's held-out real panoramas (:func:`holdout_panoramas`).
    limit : evaluate only the first scenes of the split.
    crops : perspective crops per panorama (yaws evenly spaced).

    Returns
    -------
    dict with ``all_effects``, ``raw_shadow``, ``raw_refl`` (each ``l1``, ``l2``),
    ``true_light`` (the same three with the true lighting), ``light`` and
    ``real_photos`` (see the module docstring), and what was evaluated.

    With ``executor`` of kind ``ray`` (:class:`datagen.executor.ExecutorSpec`)
    the scenes are evaluated in shards of about ``shard_scenes`` (whole
    batches), one Ray task each, whose per-scene figures come back to this
    process; the dataset and the models must be at the same paths on every
    node.  The batches are those of the local path, so are the figures.
    """
    if executor is not None and executor.shard is not None:
        raise InputError("eval: --shard is not supported (its partial figures could not be joined); "
                         "use --executor ray to spread an evaluation over a cluster")
    models = load_models(models_dir)
    data = open_split(data_dir, split, progress=progress, limit=limit)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=-(-len(data) // batch_size), desc=f"evaluating {split}", unit="batch")
    try:
        if executor is not None and executor.kind == "ray":
            from datagen.executor import RayTasks
            shared = {"data": str(Path(data_dir).resolve()), "models": str(Path(models_dir).resolve()),
                      "split": split, "limit": limit, "batch_size": batch_size}
            parts = {}
            with RayTasks(executor, evaluate_shard, shared) as tasks:
                for item in tasks.run(shard_spans(len(data), batch_size, shard_scenes)):
                    if item is not None:
                        parts[item.key[0]] = item.value
                        if bar is not None:
                            bar.update(-(-(item.key[1] - item.key[0]) // batch_size))
            parts = [parts[k] for k in sorted(parts)]
        else:
            parts = [_evaluate_span(models, data, 0, len(data), batch_size, bar)]
    finally:
        if bar is not None:
            bar.close()
    table = {mode: {row: _mean_pair(np.concatenate([p["rows"][mode][row] for p in parts])) for row, _ in ROWS}
             for mode in ("net", "gt")}
    light = {k: float(np.mean(v)) for k, v in light_errors(np.concatenate([p["est"] for p in parts]),
                                                           np.concatenate([p["gt"] for p in parts])).items()}
    result = {
        "split": split, "scenes": len(data), "data": str(Path(data_dir).resolve()),
        "dataset": manifest_summary(data.manifest),
        "models": {k: m.path for k, m in models.items()},
        **table["net"], "true_light": table["gt"], "light": light,
        "definitions": {"l1": "mean over scenes of mean |I - I_gt| over pixels and channels",
                        "l2": "mean over scenes of sqrt(mean (I - I_gt)^2) over pixels and channels",
                        "lighting": "the light net's estimate (true_light: the scene's lighting)"},
    }
    pano_list = list(panoramas) if panoramas is not None else holdout_panoramas(data.manifest.raw)
    result["real_photos"] = real_photo_check(models["light"], pano_list, crops) if pano_list else {
        "skipped": "no held-out panoramas given or recorded in the manifest"}
    return result


def _mean_pair(rows: np.ndarray) -> dict[str, float]:
    return {"l1": float(rows[:, 0].mean()), "l2": float(rows[:, 1].mean())}


def holdout_panoramas(manifest: dict) -> list[str]:
    """Files of the real equirectangular panoramas a dataset kept out of
    training (:func:`nets.real_crops.manifest_panoramas` of ``holdout_sources``)."""
    from .real_crops import manifest_panoramas
    return manifest_panoramas(manifest, "holdout_sources")


def real_photo_check(model: NetModel, panoramas: Sequence[str], crops: int = CROPS_PER_PANORAMA) -> dict:
    """Light-net figures on perspective crops of real panoramas (module docstring)."""
    from renderer.image_io import read_image
    from renderer.panorama import crop_coefficients, panorama_coefficients
    from renderer.sh import window_lighting
    from .real_crops import crop_view
    est, tru, names = [], [], []
    for path in panoramas:
        pano = read_image(path, max_pixels=64_000_000).rgb
        projected = panorama_coefficients(pano)      # once per panorama, not per crop
        for k in range(crops):
            yaw = 360.0 * k / crops
            view = crop_view(pano, yaw_deg=yaw, pitch_deg=CROP_PITCH_DEG, fov_y_deg=CROP_FOV_DEG, size=LIGHT_SIZE)
            est.append(model.run(B=np.moveaxis(view, -1, 0)[None])["sh"][0].astype(np.float64))
            tru.append(window_lighting(crop_coefficients(projected, yaw))[0])   # crop_lighting(pano, yaw)
            names.append(f"{Path(path).stem}@{yaw:g}")
    est, tru = np.asarray(est), np.asarray(tru)
    net = {k: float(np.mean(v)) for k, v in light_errors(est, tru).items()}
    amb = {k: float(np.mean(v)) for k, v in light_errors(ambient_baseline(tru), tru).items()}
    return {"panoramas": [str(p) for p in panoramas], "crops": len(names), "pitch_deg": CROP_PITCH_DEG,
            "fov_y_deg": CROP_FOV_DEG, "light_net": net, "ambient_baseline": amb}


def format_markdown(result: dict) -> str:
    """A Markdown report of :func:`evaluate`'s result."""
    lines = [f"# Evaluation on the {result['split']} split ({result['scenes']} scenes)", "",
             f"Dataset `{result['data']}`; models: " + ", ".join(f"`{p}`" for p in result["models"].values()), "",
             "## Paper Table 2 protocol", "",
             "| Loss | " + " | ".join(t for _, t in ROWS) + " |", "|---|" + "---|" * len(ROWS)]
    for metric in ("l1", "l2"):
        lines.append(f"| {metric.upper()} | " + " | ".join(f"{result[r][metric]:.4f}" for r, _ in ROWS) + " |")
    lines += ["", "With the true lighting instead of the light net's estimate:", "",
              "| Loss | " + " | ".join(t for _, t in ROWS) + " |", "|---|" + "---|" * len(ROWS)]
    for metric in ("l1", "l2"):
        lines.append(f"| {metric.upper()} | " + " | ".join(f"{result['true_light'][r][metric]:.4f}"
                                                          for r, _ in ROWS) + " |")
    lines += ["", f"L1: {result['definitions']['l1']}; L2: {result['definitions']['l2']}.", "",
              "## Light estimation", "",
              "| | coeff. L1 | sphere RMSE | si-RMSE | rel. RMSE | rel. si-RMSE | brightness × |",
              "|---|---|---|---|---|---|---|", _light_row("synthetic " + result["split"], result["light"])]
    real = result.get("real_photos", {})
    if "light_net" in real:
        lines += [_light_row(f"real crops ({real['crops']}): light net", real["light_net"]),
                  _light_row("real crops: ambient-only baseline", real["ambient_baseline"]), "",
                  "Real crops: " + ", ".join(f"`{Path(p).name}`" for p in real["panoramas"]) +
                  f", {real['crops'] // len(real['panoramas'])} yaws each, pitch {real['pitch_deg']}°, "
                  f"vertical FOV {real['fov_y_deg']}°."]
    else:
        lines += ["", f"Real-photo check skipped: {real.get('skipped', 'not run')}."]
    lines += ["", "Sphere: a white diffuse sphere seen along +Y, E/π from renderer.sh.eval_irradiance; "
              "relative figures divide by the RMS of the true sphere. Brightness ×: the geometric mean of "
              "estimated / true mean radiance c_0.", ""]
    return "\n".join(lines)


def _light_row(label: str, f: dict) -> str:
    return (f"| {label} | {f['coeff_l1']:.4f} | {f['sphere_rmse']:.4f} | {f['sphere_si_rmse']:.4f} | "
            f"{f['sphere_rel_rmse']:.4f} | {f['sphere_rel_si_rmse']:.4f} | {math.exp(f['brightness_log_ratio']):.3f} |")


def write_report(result: dict, out_stem: str | os.PathLike) -> tuple[str, str]:
    """Write ``<out_stem>.json`` and ``<out_stem>.md`` atomically; returns both paths."""
    from renderer.atomic import atomic_write_text
    stem = Path(out_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    js, md = stem.with_name(stem.name + ".json"), stem.with_name(stem.name + ".md")
    atomic_write_text(js, json.dumps(result, indent=2, default=float, allow_nan=False) + "\n")
    atomic_write_text(md, format_markdown(result))
    return str(js), str(md)


def embed_figures(result: dict, models_dir: str | os.PathLike) -> list[str]:
    """Put the evaluation figures into each model's ``evaluation`` metadata."""
    from .model_files import update_metadata
    figures = {k: result[k] for k in ("split", "scenes", "all_effects", "raw_shadow", "raw_refl",
                                      "true_light", "light", "real_photos", "definitions")}
    figures["dataset"] = result.get("dataset")
    paths = []
    for kind in NET_NAMES:
        path = Path(models_dir) / NET_SPECS[kind].file_name
        update_metadata(path, {"evaluation": figures})
        paths.append(str(path))
    return paths


def check_finite(result: dict) -> None:
    """Raise InputError when a figure is not finite (a broken model)."""
    for row, _ in ROWS:
        for metric in ("l1", "l2"):
            if not math.isfinite(result[row][metric]):
                raise InputError(f"evaluation: {row} {metric} is {result[row][metric]}: the models give non-finite "
                                 f"images")
