"""Flicker of the lighting estimate over a shot, against the truth (issue 17 item 1).

**The test shot** (:func:`make_shot`): a camera pans slowly across a
panorama made for the test (:func:`synthetic_panorama`: a procedural sky
with a sun, clouds, a skyline and a textured ground, seeded; it is none of
the panoramas the shipped prior ``resources/models/light_prior.npz`` was
learnt from, which are all real Poly Haven captures).  Frame k looks at yaw
``yaw0 + k · step`` with a fixed pitch and field of view, rendered at twice
the size and area-averaged, at a fixed exposure (a video camera's, set on the
first frame: its mean at 0.18), clipped at 1, with per-frame sensor noise,
sRGB and 8 bits: what a PNG sequence off a camera holds.  The truth of frame
k is the panorama's luminance SH (exposure applied) rotated into that frame's
world frame (:func:`renderer.panorama.photo_frame_rotation`), unwindowed, as
:mod:`nets.light_eval` defines it.

**Figures** (:func:`flicker_figures`), all on the irradiance of a sphere of
normals (what the renderer draws from the lighting):

- *change*: the mean over consecutive frames of the RMS change of the
  irradiance, relative to the RMS irradiance of the frame;
- *ratio*: the estimate's mean change over the truth's (target ≤ 1.5);
- *accuracy*: the median over frames of the scale-invariant RMSE of the
  estimate against the truth (:func:`nets.light_eval.photo_figures`), and the
  median angle between their dominant directions.

``python -m nets.light_flicker`` makes the shot, estimates every frame with
the shipped prior, stabilises (:mod:`nets.light_temporal`) and prints the
figures as JSON; ``--out DIR`` also writes the frames ``shot.0001.png`` …
and ``truth.json`` (what the batch-replay test renders).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from renderer.sh import RGB_TO_LUMA, eval_irradiance, fibonacci_sphere

__all__ = ["ShotSpec", "synthetic_panorama", "make_shot", "flicker_figures", "estimate_shot", "main"]

_NORMALS = fibonacci_sphere(1024)


@dataclass(frozen=True)
class ShotSpec:
    """The camera and the frames of the test shot."""

    frames: int = 48
    width: int = 192
    height: int = 108
    fov_y_deg: float = 50.0
    pitch_deg: float = 12.0
    yaw0_deg: float = 20.0
    step_deg: float = 0.5          # the pan per frame (positive: to the left)
    noise: float = 0.01            # sensor noise, std in linear units before the 8-bit code
    seed: int = 17


def _noise_texture(rng: np.random.Generator, height: int, width: int, cells: tuple[int, int]) -> np.ndarray:
    """Smooth seeded noise in [0, 1], wrapping in azimuth: (height, width) float32."""
    import cv2
    rows, cols = cells
    base = rng.random((rows, cols)).astype(np.float32)
    wrapped = np.concatenate([base, base[:, :1]], axis=1)
    big = cv2.resize(wrapped, (width + width // cols, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[:, :width], 0.0, 1.0)


def synthetic_panorama(seed: int = 17, height: int = 256, width: int = 512) -> np.ndarray:
    """A procedural outdoor panorama (H, W, 3) float32, linear, renderer.panorama's convention.

    A blue sky brighter towards the horizon with clouds, a sun 35° high, a
    skyline of buildings of random heights and shades up to 12° above the
    horizon, and a textured ground lit by the sun.
    """
    from renderer.panorama import direction_to_equirect  # noqa: F401  (the convention this follows)
    rng = np.random.default_rng(seed)
    rows = (np.arange(height) + 0.5) / height
    cols = (np.arange(width) + 0.5) / width
    theta = rows * np.pi                          # polar angle from +Z
    phi = (0.5 - cols) * 2.0 * np.pi              # azimuth; column W/2 looks at +X, left is +Y
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack([st * np.cos(phi)[None, :], st * np.sin(phi)[None, :], np.broadcast_to(ct, (height, width))], -1)
    z = d[..., 2]
    sun_el, sun_az = math.radians(35.0), math.radians(40.0)
    sun = np.array([math.cos(sun_el) * math.cos(sun_az), math.cos(sun_el) * math.sin(sun_az), math.sin(sun_el)])
    cosang = np.clip(d @ sun, -1.0, 1.0)
    ang = np.arccos(cosang)
    sky = np.array([0.35, 0.55, 1.0], np.float32)[None, None, :] * (0.5 + 0.5 * (1.0 - np.clip(z, 0, 1)))[..., None]
    clouds = _noise_texture(rng, height, width, (8, 24))
    cloud = np.clip((clouds - 0.45) * 2.5, 0.0, 1.0)[..., None]
    sky = sky * (1.0 - cloud) + 1.1 * cloud
    glow = (6.0 * np.exp(-ang / 0.15) + 150.0 * (ang < math.radians(2.0)))[..., None]
    sky = sky + glow * np.array([1.0, 0.95, 0.85], np.float32)
    # skyline: buildings of random height and shade per azimuth segment
    segs = 40
    heights = np.radians(rng.uniform(0.0, 12.0, segs)) * (rng.random(segs) < 0.7)
    shades = rng.uniform(0.15, 0.6, segs)
    seg = np.minimum((cols * segs).astype(int), segs - 1)
    elev = np.pi / 2 - theta
    building = (elev[:, None] >= 0) & (elev[:, None] < heights[seg][None, :])
    wall = shades[seg][None, :] * (0.8 + 0.4 * _noise_texture(rng, height, width, (32, 160)))
    ground_tex = 0.15 + 0.35 * _noise_texture(rng, height, width, (48, 192))
    ground = (ground_tex * 3.0)[..., None] * np.array([0.55, 0.5, 0.42], np.float32)
    pano = np.where((z < 0)[..., None], ground, sky)
    pano = np.where(building[..., None], (wall * 2.0)[..., None] * np.array([0.8, 0.78, 0.75]), pano)
    return np.ascontiguousarray(pano, dtype=np.float32)


def make_shot(spec: ShotSpec = ShotSpec(), pano: np.ndarray | None = None):
    """The test shot: frames and their true lighting.

    Returns
    -------
    frames : list of (height, width, 3) uint8 sRGB frames
    truth : (frames, 9) float64, each frame's true luminance SH in its world frame (unwindowed)
    yaws : (frames,) float64, each frame's yaw in the panorama (degrees)
    pano : the panorama
    """
    from nets.inference import resize
    from renderer.colour import linear_to_srgb
    from renderer.panorama import crop_coefficients, crop_perspective, panorama_coefficients
    pano = synthetic_panorama(spec.seed) if pano is None else pano
    rng = np.random.default_rng(spec.seed + 1)
    coeffs = panorama_coefficients(pano)                       # (9, 3), panorama frame
    yaws = spec.yaw0_deg + spec.step_deg * np.arange(spec.frames)
    exposure = None
    frames, truth = [], []
    for yaw in yaws:
        raw = crop_perspective(pano, yaw_deg=float(yaw), pitch_deg=spec.pitch_deg, fov_y_deg=spec.fov_y_deg,
                               width=2 * spec.width, height=2 * spec.height)
        raw = resize(raw, spec.width, spec.height)
        if exposure is None:
            exposure = 0.18 / max(float(np.mean(raw[..., :3] @ RGB_TO_LUMA)), 1e-12)
        img = raw[..., :3] * exposure + rng.normal(0.0, spec.noise, raw[..., :3].shape)
        img = np.clip(img, 0.0, 1.0)
        frames.append(np.round(linear_to_srgb(img.astype(np.float32)) * 255.0).astype(np.uint8))
        truth.append(crop_coefficients(coeffs * exposure, float(yaw)))
    return frames, np.asarray(truth), yaws, pano


def _irradiance(c: np.ndarray) -> np.ndarray:
    return eval_irradiance(np.asarray(c, np.float64), _NORMALS)


def flicker_figures(estimates: np.ndarray, truth: np.ndarray) -> dict:
    """The figures of the module docstring for (n, 9) estimates against the (n, 9) truth."""
    from nets.light_eval import photo_figures

    def change(cs):
        e = [_irradiance(c) for c in cs]
        steps = [math.sqrt(float(np.mean((b - a) ** 2))) / max(math.sqrt(float(np.mean(b * b))), 1e-30)
                 for a, b in zip(e[:-1], e[1:])]
        return float(np.mean(steps))

    est_change, true_change = change(estimates), change(truth)
    figs = [photo_figures(e, t) for e, t in zip(estimates, truth)]
    return {"change": est_change, "true_change": true_change,
            "ratio": est_change / true_change if true_change > 0 else float("inf"),
            "median_si_rmse": float(np.median([f["si_rmse"] for f in figs])),
            "median_angle_deg": float(np.median([f["angle_deg"] for f in figs]))}


def estimate_shot(frames, spec: ShotSpec, prior=None, sigma: float | None = None) -> dict:
    """Per-frame and stabilised estimates of the frames (uint8 sRGB), the camera known.

    Returns a dict with ``per_frame`` (n, 9), ``stable`` (n, 9) (both windowed
    as the SH Lighting node renders them) and ``pan`` (n,) the measured yaws.
    """
    from nets.light_eval import rendered
    from nets.light_prior import estimate_lighting, load_prior
    from nets.light_temporal import DEFAULT_SIGMA, PanTracker, stabilise, thumbnail
    from renderer.colour import srgb_to_linear
    prior = load_prior() if prior is None else prior
    sh, rgb, pan, tracker = [], [], [], PanTracker()
    for frame in frames:
        lin = srgb_to_linear(frame.astype(np.float32) / 255.0).astype(np.float32)
        est = estimate_lighting(prior, lin, fov_y_deg=spec.fov_y_deg, pitch_deg=spec.pitch_deg, roll_deg=0.0)
        c = rendered(est.sh)
        sh.append(c)
        rgb.append(c[:, None] * np.ones(3))
        pan.append(tracker.add(thumbnail(lin), fov_y_deg=spec.fov_y_deg, pitch_deg=spec.pitch_deg))
    stable, _ = stabilise(sh, rgb, pan, DEFAULT_SIGMA if sigma is None else sigma)
    return {"per_frame": np.asarray(sh), "stable": stable, "pan": np.asarray(pan)}


def write_shot(out: Path, frames, truth: np.ndarray, yaws: np.ndarray, spec: ShotSpec) -> list[Path]:
    """Write ``shot.0001.png`` … and ``truth.json`` (the spec, yaws and true SH) into ``out``."""
    from renderer.atomic import atomic_write_bytes
    import cv2
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, frame in enumerate(frames, start=1):
        p = out / f"shot.{k:04d}.png"
        ok, png = cv2.imencode(".png", frame[..., ::-1])
        atomic_write_bytes(p, png.tobytes())
        paths.append(p)
    doc = {"spec": spec.__dict__, "yaw_deg": yaws.tolist(), "truth": truth.tolist()}
    atomic_write_bytes(out / "truth.json", json.dumps(doc, indent=1).encode())
    return paths


def stack_figures(folder: Path, truth_path: Path) -> dict:
    """Figures of a rendered shot: the lighting its stacks record (``rendered``) and, when
    the run had stable lighting, its per-frame estimates, against the truth."""
    from renderer.layer_stack import read_layer_stack
    if truth_path is None:
        raise SystemExit("--stacks needs --truth (the shot's truth.json)")
    truth = np.asarray(json.loads(Path(truth_path).read_text())["truth"], np.float64)
    stacks = sorted(Path(folder).glob("*.exr"))
    if len(stacks) != len(truth):
        raise SystemExit(f"{folder}: {len(stacks)} stacks for {len(truth)} frames of truth")
    rendered_sh = np.stack([np.asarray(read_layer_stack(p).metadata["sh_coefficients"], np.float64) for p in stacks])
    out = {"frames": len(stacks), "rendered": flicker_figures(rendered_sh, truth)}
    record = Path(folder) / ".neucomp_lighting.json"
    if record.is_file():
        doc = json.loads(record.read_text())
        node = doc["nodes"][0]
        out["per_frame_estimate"] = flicker_figures(np.stack([f[node]["estimate"] for f in doc["frames"]]), truth)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nets.light_flicker", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="also write the frames and truth.json here")
    ap.add_argument("--frames", type=int, default=ShotSpec.frames)
    ap.add_argument("--step", type=float, default=ShotSpec.step_deg, help="pan per frame, degrees")
    ap.add_argument("--sigma", type=float, default=None, help="smoothing width in frames (default: the shipped)")
    ap.add_argument("--stacks", type=Path, metavar="DIR",
                    help="instead: the figures of a rendered shot, from the sh_coefficients of DIR/*.exr "
                         "and DIR/.neucomp_lighting.json (neucomp run --layers [--stable-lighting]) "
                         "against --truth")
    ap.add_argument("--truth", type=Path, help="with --stacks: the shot's truth.json (written by --out)")
    args = ap.parse_args(argv)
    if args.stacks is not None:
        print(json.dumps(stack_figures(args.stacks, args.truth), indent=2))
        return 0
    spec = ShotSpec(frames=args.frames, step_deg=args.step)
    frames, truth, yaws, _ = make_shot(spec)
    if args.out:
        write_shot(args.out, frames, truth, yaws, spec)
    res = estimate_shot(frames, spec, sigma=args.sigma)
    pan_err = float(np.max(np.abs((res["pan"] - res["pan"][0]) - (yaws - yaws[0]))))
    print(json.dumps({"frames": spec.frames, "step_deg": spec.step_deg,
                      "per_frame": flicker_figures(res["per_frame"], truth),
                      "stabilised": flicker_figures(res["stable"], truth),
                      "pan_max_error_deg": pan_err}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
