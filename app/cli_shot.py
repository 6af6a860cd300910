"""``neucomp run`` over a shot: frame patterns, videos, --frames, --stable-lighting,
--movie (nodes/sequence.py).  Imports no Qt and no torch."""
from __future__ import annotations

import sys
from pathlib import Path


def add_shot_arguments(run) -> None:
    """The shot options of ``neucomp run`` (the parser ``run``)."""
    from nets.light_temporal import DEFAULT_SIGMA
    run.add_argument("--frames", metavar="FIRST-LAST",
                     help="frame range of a frame pattern (shot.####.exr, shot.%%04d.png) or a video (frames "
                          "numbered from 1); default: every frame found")
    run.add_argument("--stable-lighting", nargs="?", type=float, const=DEFAULT_SIGMA, default=None,
                     metavar="SIGMA", help="smooth the estimated lighting over the shot (a Gaussian of SIGMA "
                     f"frames, default {DEFAULT_SIGMA:g}, after undoing the camera's pan; 'inf': one lighting "
                     "for the shot)")
    run.add_argument("--movie", choices=["h264", "prores"],
                     help="also encode the composites into a preview movie (H.264 .mp4 or ProRes .mov)")
    run.add_argument("--fps", type=float, default=24.0, help="frame rate of the preview movie (default 24)")
    run.add_argument("--static-camera", action="store_true",
                     help="one camera for the whole shot: a camera node in auto mode is estimated on every "
                          "frame first and set to the median of the estimates (FOV, pitch, roll)")
    run.add_argument("--camera-chan", metavar="FILE.chan",
                     help="the camera per frame from a Nuke .chan file (frame tx ty tz rx ry rz vfov): keys of the "
                          "camera node's height, pitch, roll and FOV (its mode set to manual), and of the objects' "
                          "x, y and yaw so that they stay still in the world as the camera turns and moves; its "
                          "yaw is the pan --stable-lighting undoes")
    run.add_argument("--chan-units-mm", type=float, default=1000.0, metavar="MM",
                     help="millimetres of one .chan unit (default 1000: metres)")


def wants_shot(args) -> bool:
    """True when ``neucomp run``'s arguments make it a shot (a frame pattern, a video, or a shot option)."""
    from nodes.sequence import is_shot
    return bool(is_shot(args.input) or getattr(args, "frames", None) or getattr(args, "movie", None)
                or getattr(args, "stable_lighting", None) is not None or getattr(args, "camera_chan", None)
                or getattr(args, "static_camera", False))


def _progress(quiet: bool):
    if quiet:
        return None
    from tqdm import tqdm

    def wrap(frames, done=0, what="frames"):
        # n / total, the rate and the time left of the frames still to render
        return tqdm(frames, desc=what, unit="frame", initial=done, total=done + len(frames), file=sys.stderr,
                    dynamic_ncols=True, smoothing=0.1)
    return wrap


def _import_chan(graph, path: str, units_mm: float):
    """Key the graph's camera node from a .chan file; returns the yaw keys."""
    from nodes.animation import chan_keys
    from nodes.errors import GraphError
    cameras = sorted(i for i, n in graph.nodes.items() if n.type == "camera")
    camera = "camera" if "camera" in cameras else (cameras[0] if len(cameras) == 1 else None)
    if camera is None:
        raise GraphError(f"--camera-chan: the graph has {'no' if not cameras else 'several'} camera nodes "
                         f"({', '.join(cameras) or 'none'}); it keys the one named 'camera' or the only one")
    if units_mm <= 0:
        raise GraphError("--chan-units-mm must be positive")
    from nodes.animation import place_objects
    keys = chan_keys(path, units_mm=units_mm)
    graph.set_param(camera, "mode", "manual")
    graph.animation.setdefault(camera, {}).update(
        {k: v for k, v in keys.items() if k in ("height_mm", "pitch_deg", "roll_deg", "fov_y_deg")})
    place_objects(graph, keys, sorted(i for i, n in graph.nodes.items() if n.type == "object"))
    return keys["yaw_deg"]


def cmd_run_shot(args) -> int:
    from nodes.run_options import apply_assignments
    from nodes.evaluate import Evaluator
    from nodes.graph_file import load_graph
    from nodes.sequence import expand_shot, frames_done, replay_shot
    from renderer.errors import InputError

    from .cli_run import _NodeMessages, _report, layer_names, layer_precision
    graph = load_graph(args.graph)
    apply_assignments(graph, args.set)
    items, problems = expand_shot(args.input, args.frames)
    output_dir = Path(args.output)
    if output_dir.exists() and not output_dir.is_dir():
        raise InputError(f"--output {output_dir}: exists and is not a folder")
    if not items:
        for what, message in problems:
            print(f"  FAILED {what}: {message}", file=sys.stderr)
        raise InputError("--input: no frame to render")
    if args.stable_lighting is not None and not args.stable_lighting >= 0:     # NaN too
        raise InputError("--stable-lighting: SIGMA must be 0 or more (frames)")
    if args.camera_chan and args.static_camera:
        raise InputError("--camera-chan and --static-camera: choose one (an imported camera moves)")
    camera_yaw = _import_chan(graph, args.camera_chan, args.chan_units_mm) if args.camera_chan else None
    evaluator = Evaluator(graph)
    messages = _NodeMessages(graph, evaluator, args.quiet)
    try:
        result = replay_shot(graph, items, output_dir, layers=args.layers, fmt=args.format,
                             input_node=args.input_node, progress=_progress(args.quiet), evaluator=evaluator,
                             stable_sigma=args.stable_lighting, movie=args.movie, fps=args.fps,
                             camera_yaw=camera_yaw, static=args.static_camera,
                             layer_precision=layer_precision(args), layer_names=layer_names(args))
    except KeyboardInterrupt:
        print(f"neucomp run: stopped; {frames_done(output_dir)} of {len(items)} frames are done and kept in "
              f"{output_dir}; run the same command again to resume", file=sys.stderr)
        raise
    finally:
        messages.close()
    result.failures[:0] = problems
    if getattr(result, "camera", None):
        c = result.camera
        print(f"static camera ({c['node']}): fov_y_deg {c['fov_y_deg']:.2f}, pitch_deg {c['pitch_deg']:.2f}, "
              f"roll_deg {c['roll_deg']:.2f} (median of {c['frames']} frames' estimates)", file=sys.stderr)
    if result.skipped:
        print(f"resumed: {len(result.skipped)} frame(s) finished by an earlier run kept", file=sys.stderr)
    if getattr(result, "movie", None):
        missing = getattr(result, "movie_missing", 0)
        print(f"preview movie: {result.movie}" + (f" (without the {missing} frame(s) that failed)" if missing else ""),
              file=sys.stderr)
    return _report(result, output_dir)
