"""Shots in batch replay (issue 17 item 1): frame patterns, videos through PyAV,
resuming runs, preview movies and temporally stable lighting.

The test shot is made here (:mod:`nets.light_flicker`: a camera panning
across a procedural panorama that the shipped prior never saw, with its true
SH per frame); nothing reads the panorama cache.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nets.light_flicker import ShotSpec, estimate_shot, flicker_figures, make_shot, write_shot
from nets.light_temporal import pan_step, stabilise, thumbnail
from nodes.graph import Graph
from nodes.sequence import (RUN_RECORD, VideoFrame, expand_shot, parse_frame_pattern, parse_frame_range,
                            replay_shot)
from renderer.errors import InputError
from renderer.sh import rotate_about_z

REPO = Path(__file__).resolve().parents[1]
MAIN = "import sys; from app.cli import main; sys.exit(main(sys.argv[1:]))"
SMALL = ShotSpec(frames=48, width=96, height=54)


@pytest.fixture(scope="module")
def small_shot(tmp_path_factory):
    """The 48-frame test shot at 96 × 54, written as shot.0001.png … with truth.json."""
    out = tmp_path_factory.mktemp("shot")
    frames, truth, yaws, _ = make_shot(SMALL)
    write_shot(out, frames, truth, yaws, SMALL)
    return out, frames, truth, yaws


def _light_graph() -> Graph:
    """photo → manual camera → estimated lighting; the viewer shows the photo and the
    stack records the lighting (a graph that runs in milliseconds a frame)."""
    g = Graph()
    g.add_node("load_image", "photo", {})
    g.add_node("camera", "camera", {"mode": "manual", "fov_y_deg": SMALL.fov_y_deg, "pitch_deg": SMALL.pitch_deg})
    g.add_node("sh_light", "light", {"mode": "estimate"})
    g.add_node("viewer", "viewer", {})
    g.add_node("export_stack", "export", {})
    g.connect("photo", "info", "camera", "photo")
    g.connect("photo", "image", "light", "background")
    g.connect("camera", "camera", "light", "camera")
    g.connect("photo", "image", "viewer", "image")
    g.connect("photo", "image", "export", "composite")
    g.connect("light", "sh", "export", "sh")
    g.connect("light", "sh_rgb", "export", "sh_rgb")
    return g


def _header_sh(path: Path) -> np.ndarray:
    from renderer.layer_stack import read_layer_stack
    return np.asarray(read_layer_stack(path).metadata["sh_coefficients"], np.float64)


# ------------------------------------------------------------------ patterns

def test_frame_patterns_and_ranges():
    p = parse_frame_pattern("/a/b/shot.####.exr")
    assert (p.prefix, p.width, p.suffix) == ("/a/b/shot.", 4, ".exr")
    assert p.path(7) == Path("/a/b/shot.0007.exr")
    assert p.number("shot.0012.exr") == 12 and p.number("shot.12.exr") is None and p.number("shot.x012.exr") is None
    q = parse_frame_pattern("shot.%04d.png")
    assert (q.prefix, q.width, q.suffix) == ("shot.", 4, ".png")
    r = parse_frame_pattern("f%d.png")
    assert r.width == 0 and r.path(12) == Path("f12.png") and r.number("f12.png") == 12
    assert parse_frame_pattern("photo.png") is None
    assert parse_frame_pattern("a.##.#.png") is None            # two tokens: not a pattern
    assert parse_frame_range("1-48") == (1, 48) and parse_frame_range("12") == (12, 12)
    assert parse_frame_range(None) is None
    for bad in ("48-1", "a-b", "1-"):
        with pytest.raises(InputError):
            parse_frame_range(bad)


def test_expand_shot_finds_frames_in_order_and_reports_missing_ones(tmp_path):
    for n in (3, 1, 2, 10):
        (tmp_path / f"shot.{n:04d}.png").write_bytes(b"x")
    (tmp_path / "shot.12.png").write_bytes(b"x")               # not padded to 4: not of the pattern
    (tmp_path / "other.0001.png").write_bytes(b"x")
    items, problems = expand_shot([str(tmp_path / "shot.####.png")])
    assert [i.name for i in items] == ["shot.0001.png", "shot.0002.png", "shot.0003.png", "shot.0010.png"]
    assert not problems
    items, _ = expand_shot([str(tmp_path / "shot.%04d.png")], "2-4")
    assert [i.name for i in items] == ["shot.0002.png", "shot.0003.png", "shot.0004.png"]   # 4 is missing
    _, problems = expand_shot([str(tmp_path / "none.####.png")])
    assert problems and "matches no file" in problems[0][1]


# ------------------------------------------------------------------ video

def _ramp_frames(n=8, w=64, h=36):
    """Smooth frames, each with a bright square at its own place (frame k: column 6k)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    base = np.stack([0.1 + 0.3 * x / w, 0.1 + 0.3 * y / h, np.full_like(x, 0.2)], -1)
    frames = []
    for k in range(n):
        f = base.copy()
        f[8:24, 6 * k:6 * k + 12] = 0.9
        frames.append(f)
    return frames


@pytest.mark.parametrize("codec, ext", [("h264", ".mp4"), ("prores", ".mov")])
def test_video_written_and_read_back_by_frame(tmp_path, codec, ext):
    from renderer.colour import srgb_to_linear
    from renderer.video import read_video_frame, video_info, write_movie
    frames = _ramp_frames()
    path = tmp_path / f"clip{ext}"
    assert write_movie(frames, path, fps=24, codec=codec) == len(frames)
    assert sorted(os.listdir(tmp_path)) == [path.name]       # atomically: no temporary left
    info = video_info(path)
    assert (info.width, info.height, info.frames) == (64, 36, 8) and info.fps == pytest.approx(24.0)
    for k in (3, 1, 8, 5):                                     # forwards and back
        got = srgb_to_linear(read_video_frame(path, k).astype(np.float32) / 255.0)
        err = np.abs(got - frames[k - 1]).mean()
        others = min(np.abs(got - frames[j]).mean() for j in range(8) if j != k - 1)
        assert err < 0.02 and err < others / 2, (k, err, others)
    with pytest.raises(InputError, match="has 8 frames"):
        read_video_frame(path, 9)


def test_video_replays_frame_by_frame_with_a_preview_movie(tmp_path):
    from renderer.image_io import read_image
    from renderer.video import video_info, write_movie
    frames = _ramp_frames(6)
    clip = tmp_path / "clip.mp4"
    write_movie(frames, clip, codec="h264")
    items, problems = expand_shot([str(clip)], "2-6")
    assert [str(i) for i in items] == [f"{clip}#{n}" for n in range(2, 7)] and not problems
    assert isinstance(items[0], VideoFrame) and items[0].stem == "clip.0002"
    out = tmp_path / "out"
    result = replay_shot(_light_graph(), items, out, movie="prores", fps=12)
    assert result.ok, result.failures
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert names == ["clip.0002.png", "clip.0003.png", "clip.0004.png", "clip.0005.png", "clip.0006.png",
                     "clip.mov"]
    # each output is its own frame of the movie (frame 4 is frame 4, not frame 1 again)
    for n in (2, 4, 6):
        got = read_image(out / f"clip.{n:04d}.png").rgb
        assert np.abs(got - frames[n - 1]).mean() < 0.02
    movie = video_info(out / "clip.mov")
    assert movie.frames == 5 and movie.fps == pytest.approx(12.0) and result.movie_missing == 0
    # a frame that fails is left out of the movie, the others are in it
    items[2] = VideoFrame(tmp_path / "gone.mp4", 4)
    partial = replay_shot(_light_graph(), items, tmp_path / "partial", movie="h264")
    assert len(partial.failures) == 1 and partial.movie_missing == 1
    assert video_info(partial.movie).frames == 4
    _, problems = expand_shot([str(clip)], "4-9")
    assert problems and "has 6 frames" in problems[0][1]


# ------------------------------------------------------------------ resuming

def test_a_rerun_resumes_and_a_changed_graph_renders_again(tmp_path, small_shot):
    shot, *_ = small_shot
    items, _ = expand_shot([str(shot / "shot.####.png")], "1-6")
    out = tmp_path / "out"
    first = replay_shot(_light_graph(), items, out, layers=True)
    assert first.ok and not first.skipped and len(first.written) == 6
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    (out / "shot.0004.png").unlink()                         # a frame lost: only it is rendered again
    again = replay_shot(_light_graph(), items, out, layers=True)
    assert sorted(again.skipped) == [f"shot.{n:04d}.png" for n in (1, 2, 3, 5, 6)]
    assert list(again.written) == [str(shot / "shot.0004.png")]
    for n in (1, 2, 3, 5, 6):
        assert (out / f"shot.{n:04d}.exr").stat().st_mtime_ns == stamps[f"shot.{n:04d}.exr"]
    before = _header_sh(out / "shot.0001.exr")
    changed = _light_graph()
    changed.set_param("light", "intensity", 2.0)
    third = replay_shot(changed, items, out, layers=True)
    assert not third.skipped and len(third.written) == 6
    assert np.allclose(_header_sh(out / "shot.0001.exr"), 2.0 * before)
    assert json.loads((out / RUN_RECORD).read_text())["done"] == [f"shot.{n:04d}.png" for n in range(1, 7)]


def test_missing_frame_fails_alone(tmp_path, small_shot):
    shot, *_ = small_shot
    items, _ = expand_shot([str(shot / "shot.####.png")], "47-50")
    result = replay_shot(_light_graph(), items, tmp_path / "out")
    assert len(result.written) == 2 and [Path(f).name for f, _ in result.failures] == ["shot.0049.png",
                                                                                      "shot.0050.png"]


# ------------------------------------------------------------------ stable lighting

def test_pan_is_measured_from_the_frames(small_shot):
    from nets.light_temporal import PanTracker
    from renderer.colour import srgb_to_linear
    _, frames, _, yaws = small_shot
    thumbs = [thumbnail(srgb_to_linear(f.astype(np.float32) / 255.0)) for f in frames]
    tracker = PanTracker()
    pans = np.array([tracker.add(t, fov_y_deg=SMALL.fov_y_deg, pitch_deg=SMALL.pitch_deg) for t in thumbs])
    assert np.max(np.abs(pans - (yaws - yaws[0]))) < 1.0          # within 1° over a 23.5° pan
    for a, b in ((0, 8), (20, 10)):                                 # one step, either way
        step = pan_step(thumbs[a], thumbs[b], fov_y_deg=SMALL.fov_y_deg, pitch_deg=SMALL.pitch_deg)
        assert step == pytest.approx(yaws[b] - yaws[a], rel=0.1)
    still = pan_step(thumbs[5], thumbs[5], fov_y_deg=SMALL.fov_y_deg, pitch_deg=SMALL.pitch_deg)
    assert abs(still) < 0.05


def test_stabilise_follows_a_pan_and_removes_noise():
    rng = np.random.default_rng(5)
    light = np.array([3.0, 0.8, 1.5, 0.4, 0.3, -0.2, 0.3, 0.5, 0.2])
    yaw = np.arange(40) * 5.0                                   # a fast pan: 200° in 40 frames
    truth = np.stack([rotate_about_z(light, -y) for y in yaw])
    noisy = truth + rng.normal(0, 0.15, truth.shape)
    rgb = noisy[:, :, None] * np.ones(3)
    smooth, smooth_rgb = stabilise(noisy, rgb, yaw, sigma=6.0)
    assert np.allclose(smooth_rgb[:, :, 1], smooth)
    err = lambda e: float(np.sqrt(np.mean((e - truth) ** 2)))  # noqa: E731
    assert err(smooth) < 0.4 * err(noisy)
    ignored, _ = stabilise(noisy, rgb, np.zeros_like(yaw), sigma=6.0)   # the pan not undone: it lags
    assert err(smooth) < 0.5 * err(ignored)
    same, _ = stabilise(noisy, rgb, yaw, sigma=0)
    assert np.array_equal(same, noisy)


def test_flicker_target_on_the_test_shot(small_shot):
    """Stabilised: the mean frame-to-frame change at most 1.5 × the truth's, accuracy no worse."""
    _, frames, truth, _ = small_shot
    res = estimate_shot(frames, SMALL)
    per_frame, stable = flicker_figures(res["per_frame"], truth), flicker_figures(res["stable"], truth)
    assert stable["ratio"] <= 1.5, stable
    assert stable["ratio"] < per_frame["ratio"]
    assert stable["median_si_rmse"] <= per_frame["median_si_rmse"] * 1.02
    assert stable["median_angle_deg"] <= per_frame["median_angle_deg"] + 1.0


def test_stable_lighting_in_batch_replay_is_what_the_stacks_record(tmp_path, small_shot):
    shot, _, truth, _ = small_shot
    items, _ = expand_shot([str(shot / "shot.####.png")], "1-16")
    out = tmp_path / "out"
    result = replay_shot(_light_graph(), items, out, layers=True, stable_sigma=8.0)
    assert result.ok, result.failures
    record = json.loads((out / ".neucomp_lighting.json").read_text())
    stacks = np.stack([_header_sh(out / f"shot.{n:04d}.exr") for n in range(1, 17)])
    stable = np.stack([f["light"]["stable"] for f in record["frames"]])
    estimate = np.stack([f["light"]["estimate"] for f in record["frames"]])
    assert np.allclose(stacks, stable, rtol=1e-5, atol=1e-6)
    assert not np.allclose(stable, estimate)
    assert flicker_figures(stacks, truth[:16])["change"] < flicker_figures(estimate, truth[:16])["change"]
    graph = _light_graph()
    plain = replay_shot(graph, items[:2], tmp_path / "plain", layers=True)
    assert plain.ok and not graph.nodes["light"].overrides                # no override left behind
    assert np.allclose(_header_sh(tmp_path / "plain" / "shot.0001.exr"), estimate[0])


# ------------------------------------------------------------------ the 48-frame shot, killed and resumed

def _start(argv):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
    return subprocess.Popen([sys.executable, "-c", MAIN, *argv], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_frames(proc, out: Path, count: int, seconds: float = 300.0) -> list[str]:
    deadline = time.monotonic() + seconds
    done: list[str] = []
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            done = json.loads((out / RUN_RECORD).read_text())["done"]
        except (OSError, ValueError, KeyError):
            done = []
        if len(done) >= count:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    return done


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="kills a process group")
def test_48_frame_shot_with_layers_stopped_killed_and_resumed_meets_the_flicker_target(tmp_path, small_shot):
    """The default graph (object, PRT, networks) over the 48-frame shot with layers and
    stable lighting: terminated (SIGTERM, as Ctrl-C unwinds) mid-shot, resumed and
    killed (SIGKILL), resumed again: every frame there once, the frames finished
    before each stop untouched, no temporary left, and the lighting the stacks
    record within the flicker target."""
    from renderer.layer_stack import read_layer_stack
    shot, _, truth, _ = small_shot
    out = tmp_path / "out"
    argv = ["run", str(REPO / "resources/graphs/default.json"), "--input", str(shot / "shot.####.png"),
            "--output", str(out), "--layers", "--stable-lighting", "-q",
            "--set", "camera.mode=manual", "--set", f"camera.fov_y_deg={SMALL.fov_y_deg}",
            "--set", f"camera.pitch_deg={SMALL.pitch_deg}"]
    first = _start(argv)
    _wait_for_frames(first, out, 6)
    os.killpg(first.pid, signal.SIGTERM)
    _, stderr = first.communicate(timeout=60)
    assert first.returncode == 143, stderr
    stopped = json.loads((out / RUN_RECORD).read_text())["done"]
    assert f"{len(stopped)} of 48 frames are done and kept" in stderr
    second = _start(argv)
    _wait_for_frames(second, out, len(stopped) + 6)
    os.killpg(second.pid, signal.SIGKILL)
    second.wait()
    kept = {p.name: p.read_bytes() for p in out.glob("shot.*.png")}
    finished = json.loads((out / RUN_RECORD).read_text())["done"]
    assert finished[:len(stopped)] == stopped and len(stopped) < len(finished) < 48
    third = _start(argv)
    _, stderr = third.communicate(timeout=600)
    assert third.returncode == 0, stderr
    assert f"resumed: {len(finished)} frame(s)" in stderr
    pngs = sorted(p.name for p in out.glob("shot.*.png"))
    exrs = sorted(p.name for p in out.glob("shot.*.exr"))
    assert pngs == [f"shot.{n:04d}.png" for n in range(1, 49)] and len(exrs) == 48
    assert not [p for p in os.listdir(out) if ".tmp-" in p]
    for name in finished:
        assert (out / name).read_bytes() == kept[name]            # not rendered again
    stacks = np.stack([np.asarray(read_layer_stack(out / n).metadata["sh_coefficients"]) for n in exrs])
    figures = flicker_figures(stacks, truth)
    assert figures["ratio"] <= 1.5, figures
    last = read_layer_stack(out / exrs[-1])
    assert last.layer_names == "descriptive" and {"composite", "background", "matte", "colour"} <= set(last.layers)
    assert {"composite", "B", "A", "C", "S", "R"} <= set(last.spec_layers())


# ------------------------------------------------------------------ keyframes and cameras

def test_keyframe_interpolation():
    from nodes.animation import Key, value_at
    lin = [Key(1, 0.0, "linear"), Key(11, 10.0, "linear"), Key(21, 0.0, "linear")]
    assert value_at(lin, 6) == pytest.approx(5.0) and value_at(lin, 16) == pytest.approx(5.0)
    assert value_at(lin, -3) == 0.0 and value_at(lin, 40) == 0.0          # held outside the keys
    smooth = [Key(1, 0.0), Key(11, 10.0), Key(21, 30.0)]
    for k in smooth:
        assert value_at(smooth, k.frame) == pytest.approx(k.value)
    eps = 1e-3                                                               # eases in: no slope at the first key
    assert abs(value_at(smooth, 1 + eps) - 0.0) < 1e-4
    left = (value_at(smooth, 11) - value_at(smooth, 11 - eps)) / eps        # one slope through a middle key
    right = (value_at(smooth, 11 + eps) - value_at(smooth, 11)) / eps
    assert left == pytest.approx(1.5, rel=1e-2) and right == pytest.approx(1.5, rel=1e-2)
    assert value_at([Key(1, 2.0, "constant"), Key(5, 7.0)], 4.9) == 2.0
    pos = value_at([Key(0, [0.0, 10.0], "linear"), Key(10, [10.0, 0.0])], 2.5)
    assert pos == pytest.approx([2.5, 7.5])


def test_animation_in_the_graph_file_round_trips_and_bad_keys_are_named(tmp_path):
    from nodes.errors import GraphError
    from nodes.graph_file import graph_from_dict, graph_to_dict
    doc = graph_to_dict(_light_graph())
    doc["animation"] = {"light": {"intensity": [{"frame": 5, "value": 2.0, "interp": "linear"},
                                                {"frame": 1, "value": 1.0}]}}
    g = graph_from_dict(doc)
    assert [k.frame for k in g.animation["light"]["intensity"]] == [1, 5]       # sorted
    assert graph_to_dict(graph_from_dict(graph_to_dict(g)))["animation"] == graph_to_dict(g)["animation"]
    for bad, where in [({"nobody": {"x": [{"frame": 1, "value": 1}]}}, "animation.nobody"),
                       ({"light": {"mode": [{"frame": 1, "value": 1}]}}, "animation.light.mode"),
                       ({"light": {"intensity": [{"frame": 1, "value": 1}, {"frame": 1, "value": 2}]}},
                        "animation.light.intensity"),
                       ({"light": {"intensity": [{"frame": 1, "value": 1, "interp": "bezier"}]}},
                        "animation.light.intensity[0]"),
                       ({"light": {"intensity": [{"frame": float("nan"), "value": 1}]}},
                        "animation.light.intensity[0]")]:
        with pytest.raises(GraphError) as err:
            graph_from_dict(dict(doc, animation=bad))
        assert err.value.field == where, (bad, err.value.field)


def test_keyframed_parameter_is_set_per_frame_in_a_shot(tmp_path, small_shot):
    from nodes.animation import Key
    shot, *_ = small_shot
    items, _ = expand_shot([str(shot / "shot.####.png")], "1-5")
    plain = replay_shot(_light_graph(), items, tmp_path / "plain", layers=True)
    graph = _light_graph()
    graph.animation = {"light": {"intensity": [Key(1, 1.0, "linear"), Key(5, 3.0)]}}
    keyed = replay_shot(graph, items, tmp_path / "keyed", layers=True)
    assert plain.ok and keyed.ok
    for n in range(1, 6):
        ratio = _header_sh(tmp_path / "keyed" / f"shot.{n:04d}.exr") / _header_sh(tmp_path / "plain" / f"shot.{n:04d}.exr")
        assert ratio == pytest.approx(np.full(9, 1.0 + 0.5 * (n - 1)), rel=1e-6)
    graph.animation = {"light": {"intensity": [Key(1, 1.0, "linear"), Key(5, 3.0)]}}
    again = replay_shot(graph, items, tmp_path / "keyed", layers=True)
    assert len(again.skipped) == 5                      # the same keys: the same digest
    graph.animation = {"light": {"intensity": [Key(1, 1.0, "linear"), Key(5, 4.0)]}}
    assert not replay_shot(graph, items, tmp_path / "keyed", layers=True).skipped


def test_a_nuke_chan_camera_keys_the_camera_and_gives_stable_lighting_its_pan(tmp_path, small_shot):
    from app.cli import main
    from nodes.graph_file import graph_to_dict
    from renderer.layer_stack import read_layer_stack
    shot, *_ = small_shot
    graph = _light_graph()
    graph.set_param("camera", "mode", "auto")
    graph.connect("camera", "info", "export", "camera_info")
    path = tmp_path / "g.json"
    path.write_text(json.dumps(graph_to_dict(graph)))
    chan = tmp_path / "cam.chan"
    # frame tx ty tz rx ry rz vfov (Nuke: metres, Y up, degrees)
    chan.write_text("\n".join(f"{f} 0 1.5 0 {-12 - f} {0.5 * (f - 1)} {2.0 * f} {50 + f}" for f in range(1, 5)) + "\n")
    out = tmp_path / "out"
    code = main(["run", str(path), "--input", str(shot / "shot.####.png"), "--frames", "1-4", "--output", str(out),
                 "--layers", "--stable-lighting", "--camera-chan", str(chan), "-q"])
    assert code == 0
    for f in range(1, 5):
        cam = read_layer_stack(out / f"shot.{f:04d}.exr").metadata["camera"]
        assert cam["mode"] == "manual"
        assert cam["pitch_deg"] == pytest.approx(12 + f) and cam["roll_deg"] == pytest.approx(-2.0 * f)
        assert cam["fov_y_deg"] == pytest.approx(50 + f) and cam["height_mm"] == pytest.approx(1500.0)
    record = json.loads((out / ".neucomp_lighting.json").read_text())
    assert [fr["light"]["pan_deg"] for fr in record["frames"]] == pytest.approx([0.0, 0.5, 1.0, 1.5])
    chan.write_text("1 0 1.5 0 -12 0 0\n")                  # 7 numbers: no field of view
    assert main(["run", str(path), "--input", str(shot / "shot.####.png"), "--frames", "1-2", "--output",
                 str(tmp_path / "bad"), "--camera-chan", str(chan), "-q"]) == 2


def _nuke_pose(tx, ty, tz, rx, ry, rz) -> np.ndarray:
    """A Nuke camera's camera-to-world matrix (Y up, looking down −Z; rotation order ZXY:
    R = Ry · Rx · Rz), in Nuke's units."""
    def rot(axis, deg):
        a = np.radians(deg)
        c, s = np.cos(a), np.sin(a)
        m = np.eye(3)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m
    pose = np.eye(4)
    pose[:3, :3] = rot(1, ry) @ rot(0, rx) @ rot(2, rz)
    pose[:3, 3] = [tx, ty, tz]
    return pose


def test_objects_stay_still_in_the_world_under_a_chan_camera(tmp_path):
    """Where an object's base appears in each frame, placed by the keys the .chan camera
    gives it, is where a Nuke camera of the same numbers sees that point of the floor."""
    from nodes.animation import apply_frame, chan_keys, place_objects
    from renderer.camera import PhotoCamera, project_points
    lines = [(1, 0.0, 1.6, 0.0, -20.0, 0.0, 0.0, 45.0), (12, 0.3, 1.5, -0.4, -25.0, 15.0, 3.0, 40.0),
             (24, -0.5, 1.7, -1.0, -18.0, -10.0, -4.0, 50.0)]
    chan = tmp_path / "cam.chan"
    chan.write_text("\n".join(" ".join(f"{v:g}" for v in line) for line in lines) + "\n")
    keys = chan_keys(chan)                                        # metres
    graph = Graph()
    graph.add_node("object", "object", {"x": 150.0, "y": 400.0, "yaw": 30.0})
    place_objects(graph, keys, ["object"])
    w, h = 320, 240
    cam1 = PhotoCamera(fov_y_deg=45.0, height_mm=1600.0, pitch_deg=20.0, roll_deg=0.0)
    px1, _ = cam1.world_to_pixel(np.array([150.0, 400.0, 0.0]), w, h)
    # that pixel's ray through Nuke's first camera, to Nuke's floor (y = 0), in millimetres
    pose1 = _nuke_pose(*(v * 1000.0 for v in lines[0][1:4]), *lines[0][4:7])
    fx, fy, cx, cy = cam1.intrinsics(w, h)
    ray = pose1[:3, :3] @ np.array([(px1[0] - cx) / fx, -(px1[1] - cy) / fy, -1.0])
    floor = pose1[:3, 3] + ray * (-pose1[1, 3] / ray[1])
    for frame, *nums in lines:
        values = apply_frame(graph, frame)
        tx, ty, tz, rx, ry, rz, vfov = nums
        cam = PhotoCamera(fov_y_deg=vfov, height_mm=ty * 1000.0, pitch_deg=-rx, roll_deg=-rz)
        mine, _ = cam.world_to_pixel(np.array([values[("object", "x")], values[("object", "y")], 0.0]), w, h)
        nuke, _ = project_points(floor, _nuke_pose(tx * 1000, ty * 1000, tz * 1000, rx, ry, rz),
                                 cam.intrinsics(w, h))
        assert np.allclose(mine, nuke, atol=1e-6), (frame, mine, nuke)
    yaws = [k.value for k in graph.animation["object"]["yaw"]]
    assert yaws == pytest.approx([30.0, 15.0, 40.0])              # turned against the camera's yaw


@pytest.mark.slow
def test_a_keyframed_object_moves_across_the_frames_of_the_default_graph(tmp_path, small_shot):
    from nodes.animation import Key
    from nodes.graph_file import load_graph
    from renderer.layer_stack import read_layer_stack
    shot, *_ = small_shot
    graph = load_graph(REPO / "resources/graphs/default.json")
    for name, value in (("mode", "manual"), ("fov_y_deg", SMALL.fov_y_deg), ("pitch_deg", SMALL.pitch_deg)):
        graph.set_param("camera", name, value)
    graph.animation = {"object": {"x": [Key(1, -600.0, "smooth"), Key(3, 600.0)],
                                  "yaw": [Key(1, 0.0, "linear"), Key(3, 90.0)]}}
    items, _ = expand_shot([str(shot / "shot.####.png")], "1-3")
    result = replay_shot(graph, items, tmp_path / "out", layers=True)
    assert result.ok, result.failures
    cols = []
    for n in (1, 2, 3):
        stack = read_layer_stack(tmp_path / "out" / f"shot.{n:04d}.exr")
        alpha = stack.spec_layer("A")[..., 0]          # 'matte' in the default graph's descriptive names
        assert alpha.sum() > 1.0
        cols.append(float((alpha * np.arange(alpha.shape[1])[None, :]).sum() / alpha.sum()))
    assert cols[0] < cols[1] - 3 < cols[2] - 6                   # left of centre, centre, right of it
    assert graph.nodes["object"].params["x"] == 0.0              # the graph as it was after the run


def test_a_video_over_the_pixel_limit_is_refused_before_decoding_or_downscaled(tmp_path):
    from nodes.evaluate import Evaluator
    from nodes.errors import NodeError
    from renderer.video import write_movie
    clip = tmp_path / "clip.mp4"
    write_movie(_ramp_frames(3, w=160, h=90), clip, codec="h264")    # 14,400 pixels
    g = Graph()
    g.add_node("load_image", "photo", {"path": str(clip), "frame": 2, "max_megapixels": 0.01})
    with pytest.raises(NodeError, match="160 x 90 pixels.*nothing was decoded"):
        Evaluator(g).evaluate([("photo", "image")])
    g.set_param("photo", "downscale", True)
    image = Evaluator(g).evaluate([("photo", "image")])[("photo", "image")]
    assert image.shape[0] * image.shape[1] <= 10_000 and image.shape[1] > image.shape[0]


def test_an_exr_sequence_in_and_out(tmp_path, small_shot):
    """Linear EXR frames in (``shot.%04d.exr``), EXR composites out, the values kept."""
    from renderer.colour import srgb_to_linear
    from renderer.image_io import read_image, write_image
    _, frames, *_ = small_shot
    src = tmp_path / "plates"
    src.mkdir()
    for n in range(1, 4):
        write_image(src / f"plate.{n:04d}.exr", srgb_to_linear(frames[n - 1].astype(np.float32) / 255.0) * 4.0)
    items, problems = expand_shot([str(src / "plate.%04d.exr")])
    assert len(items) == 3 and not problems
    out = tmp_path / "out"
    result = replay_shot(_light_graph(), items, out, fmt="exr")
    assert result.ok, result.failures
    for n in range(1, 4):
        got = read_image(out / f"plate.{n:04d}.exr").rgb
        assert np.allclose(got, read_image(src / f"plate.{n:04d}.exr").rgb)     # linear, above 1 kept
        assert got.max() > 1.0


def test_static_camera_is_the_median_of_the_frames_estimates(tmp_path, small_shot):
    from renderer.layer_stack import read_layer_stack
    shot, *_ = small_shot
    graph = _light_graph()
    graph.set_param("camera", "mode", "auto")
    graph.connect("camera", "info", "export", "camera_info")
    items, _ = expand_shot([str(shot / "shot.####.png")], "1-8")
    per_frame = replay_shot(graph, items, tmp_path / "auto", layers=True)
    fixed = replay_shot(graph, items, tmp_path / "static", layers=True, static=True)
    assert per_frame.ok and fixed.ok and fixed.camera["frames"] == 8
    auto = [read_layer_stack(tmp_path / "auto" / f"shot.{n:04d}.exr").metadata["camera"] for n in range(1, 9)]
    static = [read_layer_stack(tmp_path / "static" / f"shot.{n:04d}.exr").metadata["camera"] for n in range(1, 9)]
    for name in ("fov_y_deg", "pitch_deg", "roll_deg"):
        estimated = [c[name] for c in auto if c["sources"][name] != "manual"]
        want = float(np.median(estimated)) if 2 * len(estimated) > 8 else graph.nodes["camera"].params[name]
        assert all(c[name] == pytest.approx(want) for c in static), name
    assert all(c["mode"] == "manual" for c in static)
    assert graph.nodes["camera"].params["mode"] == "auto"          # the graph as it was


def test_static_camera_takes_the_median_of_what_most_frames_give(tmp_path):
    """Five windows sliding across the demo photo: its lines give the roll on every
    frame (flickering by degrees); the static camera is their median on all of them."""
    from renderer.image_io import read_image, write_image
    from renderer.layer_stack import read_layer_stack
    from resources import RESOURCES_DIR
    img = read_image(RESOURCES_DIR / "demo" / "photo.png").rgb
    w = img.shape[1]
    cw = int(w * 0.85)
    for k in range(5):
        x = int(k * (w - cw) / 4)
        write_image(tmp_path / f"demo.{k + 1:04d}.png", img[:, x:x + cw])
    graph = _light_graph()
    graph.set_param("camera", "mode", "auto")
    graph.connect("camera", "info", "export", "camera_info")
    items, _ = expand_shot([str(tmp_path / "demo.####.png")])
    replay_shot(graph, items, tmp_path / "auto", layers=True)
    fixed = replay_shot(graph, items, tmp_path / "static", layers=True, static=True)
    auto = [read_layer_stack(tmp_path / "auto" / f"demo.{n:04d}.exr").metadata["camera"] for n in range(1, 6)]
    rolls = [c["roll_deg"] for c in auto if c["sources"]["roll_deg"] == "lines"]
    assert len(rolls) >= 3 and max(rolls) - min(rolls) > 1.0          # the per-frame estimate flickers
    assert fixed.camera["roll_deg"] == pytest.approx(float(np.median(rolls)))
    for n in range(1, 6):
        cam = read_layer_stack(tmp_path / "static" / f"demo.{n:04d}.exr").metadata["camera"]
        assert cam["roll_deg"] == pytest.approx(float(np.median(rolls))) and cam["mode"] == "manual"
