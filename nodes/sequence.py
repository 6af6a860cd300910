"""Shots for batch replay: frame patterns, frame ranges, video files, and the
record that lets a rerun resume.

- A **frame pattern** names the frames of a sequence with a run of ``#``
  (``shot.####.exr``: four digits, zero-padded) or a printf field
  (``shot.%04d.png``; ``%d``: unpadded).  With a frame range (``1-48``, or one
  frame ``12``) it names exactly those frames (a missing one is reported as a
  failed frame); without one, every file in the folder that matches, in
  frame order.
- A **video** (:data:`renderer.video.VIDEO_SUFFIXES`) gives one item per
  frame, :class:`VideoFrame`, numbered from 1; the range picks among them.
- A frame's outputs keep its name: ``shot.0001.png`` → ``shot.0001.png`` and,
  with layers, ``shot.0001.exr``; frame 7 of ``clip.mov`` → ``clip.0007.png``.
- The **run record** ``DIR/.neucomp_run.json`` holds a digest of what decides
  the pixels (the graph with its per-frame paths blanked, the output format,
  layers, the stable-lighting setting) and the frames finished under it.  A
  rerun with the same digest skips those frames whose files are all there; a
  different digest starts the record again (every frame is rendered anew).
"""
from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from renderer.errors import InputError, NeucompError

__all__ = ["FramePattern", "FrameFile", "VideoFrame", "frame_number", "parse_frame_pattern", "parse_frame_range", "expand_shot",
           "RunRecord", "RUN_RECORD", "run_digest", "replay_shot", "is_shot"]

#: The run record's name inside the output folder.
RUN_RECORD = ".neucomp_run.json"
_TOKEN = re.compile(r"#+|%(0?\d*)d")


@dataclass(frozen=True)
class FramePattern:
    """``prefix`` + the frame number zero-padded to ``width`` digits (0: not padded) + ``suffix``."""

    prefix: str
    width: int
    suffix: str

    def path(self, number: int) -> Path:
        return Path(f"{self.prefix}{number:0{self.width}d}{self.suffix}")

    def number(self, name: str) -> int | None:
        """The frame number of file ``name`` (the folder's entry, no folder), or None."""
        base = os.path.basename(self.prefix)
        suffix = self.suffix
        if not (name.startswith(base) and name.endswith(suffix)) or len(name) <= len(base) + len(suffix):
            return None
        digits = name[len(base):len(name) - len(suffix)]
        if not digits.isdigit():
            return None
        n = int(digits)
        return n if f"{n:0{self.width}d}" == digits else None


def parse_frame_pattern(text: str) -> FramePattern | None:
    """The pattern of ``text`` when its file name holds one frame token (``####``, ``%04d``), else None."""
    head, name = os.path.split(text)
    found = list(_TOKEN.finditer(name))
    if len(found) != 1:
        return None
    m = found[0]
    token = m.group(0)
    width = len(token) if token.startswith("#") else int(m.group(1) or 0)
    prefix = os.path.join(head, name[:m.start()]) if head else name[:m.start()]
    return FramePattern(os.path.expanduser(prefix), width, name[m.end():])


def parse_frame_range(text: str | None) -> tuple[int, int] | None:
    """``"1-48"`` → (1, 48), ``"12"`` → (12, 12), None → None.

    Raises
    ------
    InputError
        Not of that form, or the last frame before the first.
    """
    if text is None or str(text).strip() == "":
        return None
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", str(text))
    if not m:
        raise InputError(f"--frames {text!r}: expected FIRST-LAST (e.g. 1-48) or one frame number")
    first = int(m.group(1))
    last = int(m.group(2)) if m.group(2) is not None else first
    if last < first:
        raise InputError(f"--frames {text!r}: the last frame is before the first")
    return first, last


@dataclass(frozen=True)
class VideoFrame:
    """Frame ``number`` (1-based) of the video file ``video``: one item of a batch.

    It stands where a photo's path does: ``stem`` names its outputs
    (``clip.0007``), ``exists`` and ``resolve`` are the video's, and
    ``os.fspath`` gives the video's path.
    """

    video: Path
    number: int

    @property
    def stem(self) -> str:
        return f"{self.video.stem}.{self.number:04d}"

    def exists(self) -> bool:
        return self.video.is_file()

    def resolve(self) -> Path:
        return self.video.resolve()

    def __fspath__(self) -> str:
        return os.fspath(self.video)

    def __str__(self) -> str:
        return f"{self.video}#{self.number}"


@dataclass(frozen=True)
class FrameFile:
    """Frame ``number`` of a frame pattern: the file ``path`` (a photo's path would do, but
    the number drives the animation, :mod:`nodes.animation`)."""

    path: Path
    number: int

    @property
    def stem(self) -> str:
        return self.path.stem

    @property
    def name(self) -> str:
        return self.path.name

    def exists(self) -> bool:
        return self.path.exists()

    def resolve(self) -> Path:
        return self.path.resolve()

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return str(self.path)


def frame_number(item, index: int) -> int:
    """The frame number of a batch item: a pattern's or video's own, else its place (1-based)."""
    return item.number if isinstance(item, (FrameFile, VideoFrame)) else index + 1


def is_shot(patterns: Iterable[str]) -> bool:
    """True when any input is a frame pattern or a video (batch replay then runs as a shot)."""
    from renderer.video import is_video
    return any(parse_frame_pattern(p) is not None or is_video(p) for p in patterns)


def expand_shot(patterns: Sequence[str], frames: str | None = None) -> tuple[list, list[tuple[str, str]]]:
    """The items of a batch: frame patterns and videos expanded to frames, other inputs as
    :func:`nodes.batch.expand_inputs` gives them.

    Parameters
    ----------
    patterns : sequence of str
        ``--input`` values.
    frames : str, optional
        ``--frames`` (:func:`parse_frame_range`), applied to every pattern and video.

    Returns
    -------
    items : list of FrameFile, VideoFrame or Path
    problems : list of (str, str)
        Inputs that give no frame, with the reason.
    """
    from renderer.video import is_video, video_info

    from .batch import expand_inputs
    span = parse_frame_range(frames)
    items: list = []
    problems: list[tuple[str, str]] = []
    for text in patterns:
        pattern = parse_frame_pattern(text)
        if pattern is not None:
            if span is not None:
                items += [FrameFile(pattern.path(n), n) for n in range(span[0], span[1] + 1)]
                continue
            folder = Path(os.path.dirname(pattern.prefix) or ".")
            try:
                names = os.listdir(folder)
            except OSError as exc:
                problems.append((text, f"the folder {folder} cannot be listed ({exc.strerror or exc})"))
                continue
            found = sorted((n, name) for name in names if (n := pattern.number(name)) is not None)
            if not found:
                problems.append((text, "the frame pattern matches no file"))
            items += [FrameFile(folder / name, n) for n, name in found]
        elif is_video(text):
            video = Path(os.path.expanduser(text))
            try:
                count = video_info(video).frames
            except InputError as exc:
                problems.append((text, str(exc)))
                continue
            first, last = span if span is not None else (1, count)
            if last > count:
                problems.append((text, f"the video has {count} frames; frames {max(first, count + 1)}-{last} "
                                       f"do not exist"))
            items += [VideoFrame(video, n) for n in range(first, min(last, count) + 1)]
        else:
            found, bad = expand_inputs([text])
            items += found
            problems += bad
    return items, problems


def run_digest(graph_document: dict, input_node: str, exporters: Iterable[str], **options) -> str:
    """A digest of what decides a run's pixels: the graph (the input node's ``path`` and
    ``frame``, the exporters' ``path`` and the animated parameters, set per frame, blanked;
    ``ui`` left out) and ``options``."""
    doc = json.loads(json.dumps(graph_document))
    doc.pop("ui", None)
    doc.pop("app_version", None)
    nodes = doc.get("nodes", {})
    animated = [(n, tuple(params)) for n, params in doc.get("animation", {}).items()]   # set from the keys
    for node_id, keys in [(input_node, ("path", "frame")), *((e, ("path",)) for e in exporters), *animated]:
        params = nodes.get(node_id, {}).get("params", {})
        for k in keys:
            params.pop(k, None)
    text = json.dumps({"graph": doc, "options": options}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class RunRecord:
    """The run record of an output folder (module docstring); written atomically after each frame."""

    def __init__(self, folder: Path, digest: str) -> None:
        self.path = Path(folder) / RUN_RECORD
        self.digest = digest
        self.done: list[str] = []
        self.resumed = False
        try:
            old = json.loads(self.path.read_text())
        except (OSError, ValueError):
            old = None
        if isinstance(old, dict) and old.get("digest") == digest and isinstance(old.get("done"), list):
            self.done = [str(s) for s in old["done"]]
            self.resumed = bool(self.done)

    def finished(self, key: str, files: Iterable[Path]) -> bool:
        """True when frame ``key`` was finished under this digest and its ``files`` all exist."""
        return key in self.done and all(Path(f).is_file() for f in files)

    def mark(self, key: str) -> None:
        from renderer.atomic import atomic_write_text
        if key not in self.done:
            self.done.append(key)
        atomic_write_text(self.path, json.dumps({"digest": self.digest, "done": self.done}))

    def start(self) -> None:
        """Write the record (a new digest forgets the frames of the old one)."""
        from renderer.atomic import atomic_write_text
        atomic_write_text(self.path, json.dumps({"digest": self.digest, "done": self.done}))


def frames_done(folder: Path) -> int:
    """How many frames the run record of ``folder`` lists as finished (0 when it has none)."""
    try:
        return len(json.loads((Path(folder) / RUN_RECORD).read_text()).get("done", []))
    except (OSError, ValueError, AttributeError):
        return 0


def replay_shot(graph, items: Sequence, output_dir: Path, *, layers: bool = False, fmt: str = "png",
                input_node: str | None = None, progress: Callable | None = None, evaluator=None,
                stable_sigma: float | None = None, movie: str | None = None, fps: float = 24.0,
                camera_yaw: list | None = None, static: bool = False, layer_precision: str | None = None,
                layer_names: str | None = None):
    """Batch replay of a shot: every frame, resumable, optionally with stable lighting and a preview movie.

    What :func:`nodes.batch.replay` does for photos (one evaluator, a failed
    frame recorded and skipped, the folder locked, stale temporaries removed,
    outputs never over an input), and:

    - the run record (module docstring): a frame finished under the same
      digest whose files are all there is skipped (``BatchResult.skipped``),
      so a rerun after Ctrl-C, SIGTERM or SIGKILL renders only what is left;
    - ``stable_sigma``: the lighting of the SH Lighting nodes in mode
      ``estimate`` smoothed over the shot (:mod:`nodes.stable_lighting`);
    - ``movie``: ``h264`` or ``prores``: after the last frame, the composites
      of the shot's frames in order encoded into ``DIR/<name>.mp4`` (H.264)
      or ``.mov`` (ProRes) at ``fps`` (:func:`renderer.video.write_movie`),
      ``<name>`` the first frame's name without its frame number (a frame
      that failed is left out of it, ``BatchResult.movie_missing`` counts them);
    - the graph's keyframed parameters (:mod:`nodes.animation`) set at each
      frame's number before it is evaluated;
    - ``static``: a static camera: the camera node in mode ``auto`` estimated on
      every frame first and set, for the whole shot, to the median of the
      estimates (:func:`static_camera`; ``BatchResult.camera``), so that the
      camera does not flicker from frame to frame either;
    - ``camera_yaw``: keys of the camera's yaw (an imported ``.chan`` camera's,
      :func:`nodes.animation.chan_keys`), the pan stable lighting undoes
      instead of the one it measures from the frames.

    Parameters
    ----------
    progress : callable, optional
        ``progress(frames, done=N)`` wraps the frames left to render (N: those
        already finished), and ``progress(frames, done=0, what="lighting")``
        the estimate pass of stable lighting.
    layer_precision : str, optional
        As :func:`nodes.batch.replay`'s: the default stacks' precision
        (``auto`` when None) and, when given, every Export Layer Stack node's
        for the run; with ``layers`` it is part of the run record's digest.
    layer_names : str, optional
        As :func:`nodes.batch.replay`'s: every Export Layer Stack node's
        ``layer_names`` for the run (part of the digest, as the node's parameter).

    Returns
    -------
    nodes.batch.BatchResult
        With ``skipped``: the keys of the frames a previous run finished.
    """
    from .run_options import check_layer_names, exporter_params
    exporters = sorted(i for i, n in graph.nodes.items() if n.type == "export_stack")
    check_layer_names(layer_names)
    with exporter_params(graph, exporters, precision=layer_precision, layer_names=layer_names):
        return _replay_shot(graph, items, output_dir, layers=layers, fmt=fmt, input_node=input_node,
                            progress=progress, evaluator=evaluator, stable_sigma=stable_sigma, movie=movie,
                            fps=fps, camera_yaw=camera_yaw, static=static, layer_precision=layer_precision)


def _replay_shot(graph, items, output_dir, *, layers, fmt, input_node, progress, evaluator, stable_sigma, movie,
                 fps, camera_yaw, static, layer_precision):
    """:func:`replay_shot` with the exporters' precision set."""
    from renderer.folder_lock import folder_lock
    from renderer.image_io import write_image

    from . import stable_lighting
    from .animation import apply_frame
    from .batch import (OUTPUT_FORMATS, _plan_outputs, _refuse_overwriting_inputs, _replay_photos,
                        check_layer_precision, find_input_node, find_result, remove_stale_temporaries)
    from .evaluate import Evaluator
    from .graph_file import graph_to_dict
    if fmt not in OUTPUT_FORMATS:
        raise InputError(f"--format {fmt!r}: choose one of {', '.join(OUTPUT_FORMATS)}")
    from renderer.video import MOVIE_CODECS
    if movie is not None and movie not in MOVIE_CODECS:
        raise InputError(f"--movie {movie!r}: choose one of {', '.join(MOVIE_CODECS)}")
    input_id = find_input_node(graph, input_node)
    result_port = find_result(graph)
    exporters = sorted(i for i, n in graph.nodes.items() if n.type == "export_stack")
    output_dir = Path(output_dir).resolve()
    plan = _plan_outputs(list(items), output_dir, fmt, layers, exporters)
    _refuse_overwriting_inputs(list(items), plan)
    evaluator = evaluator or Evaluator(graph)
    keys = [out.name for out, _ in plan]
    from .animation import value_at
    precision = check_layer_precision(layer_precision)
    digest = run_digest(graph_to_dict(graph), input_id, exporters, fmt=fmt, layers=bool(layers),
                        stable_sigma=stable_sigma, static=bool(static),
                        **({"layer_precision": precision} if layers else {}),
                        camera_yaw=[k.to_dict() for k in camera_yaw] if camera_yaw else None)
    pans = None if not camera_yaw else {
        key: float(value_at(camera_yaw, frame_number(item, k))) for k, (item, key) in enumerate(zip(items, keys))}
    light_nodes = stable_lighting.estimate_nodes(graph) if stable_sigma is not None else []

    numbers = {id(item): frame_number(item, k) for k, item in enumerate(items)}
    static_params = {(n, p): graph.nodes[n].params.get(p) for n, ps in graph.animation.items()
                     if n in graph.nodes for p in ps}

    def set_input(item) -> None:
        graph.set_param(input_id, "path", str(item.resolve()) if hasattr(item, "resolve")
                        else str(Path(item).resolve()))
        if isinstance(item, VideoFrame):
            graph.set_param(input_id, "frame", item.number)
        apply_frame(graph, numbers[id(item)])       # keyframed parameters at this frame

    from .batch import BatchResult
    result = BatchResult()
    result.skipped = []
    with folder_lock(output_dir, "neucomp run"):
        remove_stale_temporaries(output_dir)
        record = RunRecord(output_dir, digest)
        record.start()
        todo = []
        for item, (out_path, stacks), key in zip(items, plan, keys):
            if record.finished(key, [out_path, *stacks.values()]):
                result.skipped.append(key)
            else:
                todo.append((item, (out_path, stacks), key))
        result.camera = None
        cameras = sorted(i for i, n in graph.nodes.items() if n.type == "camera" and n.params.get("mode") == "auto")
        restore_camera = None
        if static and cameras and todo:
            cam_id = "camera" if "camera" in cameras else cameras[0]
            wrap = (lambda xs: progress(xs, done=0, what="camera")) if progress else None
            values, counted = static_camera(graph, evaluator, items, set_input, cam_id, wrap)
            restore_camera = (cam_id, {k: graph.nodes[cam_id].params[k] for k in (*values, "mode")})
            for name, value in values.items():
                graph.set_param(cam_id, name, value)
            graph.set_param(cam_id, "mode", "manual")
            result.camera = dict(values, node=cam_id, frames=counted)
        lighting: dict = {}
        if light_nodes and todo:
            wrap = (lambda xs: progress(xs, done=0, what="lighting")) if progress else None
            lighting = stable_lighting.shot_lighting(graph, evaluator, items, keys, set_input, stable_sigma,
                                                     output_dir, digest, wrap, pans)
        iterator = progress(todo, done=len(result.skipped)) if progress else todo
        try:
            for item, planned, key in iterator:
                try:
                    if item.exists():
                        set_input(item)
                except NeucompError as exc:            # an animated value out of range at this frame
                    result.failures.append((str(item), str(exc)))
                    continue
                stable_lighting.apply(graph, light_nodes, lighting.get(key))
                one = _replay_photos(graph, [item], [planned], input_id, result_port, exporters, layers, None,
                                     evaluator, write_image, precision)
                result.written.update(one.written)
                result.failures += one.failures
                if not one.failures:
                    record.mark(key)
        finally:
            stable_lighting.apply(graph, light_nodes, None)
            for (node_id, name), value in static_params.items():      # the animated parameters as they were
                graph.nodes[node_id].params[name] = value
            if restore_camera is not None:
                for name, value in restore_camera[1].items():
                    graph.nodes[restore_camera[0]].params[name] = value
        result.movie = None
        if movie is not None:
            present = [entry for entry in plan if entry[0].is_file()]
            if present:
                result.movie = _write_preview(present, output_dir, movie, fps)
            result.movie_missing = len(plan) - len(present)
    return result


def static_camera(graph, evaluator, items: Sequence, set_input: Callable, camera_id: str,
                  progress: Callable | None = None) -> tuple[dict[str, float], int]:
    """One camera for a shot from a camera node in mode ``auto``: per value (FOV, pitch,
    roll) the median over the frames of what each frame's estimate gives, when more than
    half of the frames give it (else the node's own value).

    Returns
    -------
    values : dict
        ``fov_y_deg``, ``pitch_deg``, ``roll_deg`` for the node in mode manual.
    frames : int
        The frames whose camera was estimated.
    """
    got: dict[str, list[float]] = {"fov_y_deg": [], "pitch_deg": [], "roll_deg": []}
    frames = 0
    for item in (progress(list(items)) if progress else items):
        try:
            if not item.exists():
                continue
            set_input(item)
            info = evaluator.evaluate([(camera_id, "info")])[(camera_id, "info")]
        except NeucompError:
            continue
        frames += 1
        for name in got:
            if info["sources"].get(name, "manual") != "manual":
                got[name].append(float(info["camera"][name]))
    params = graph.nodes[camera_id].params
    # a value most frames do not give (their lines do not show it) is the node's own
    values = {name: (float(np.median(v)) if 2 * len(v) > frames else float(params[name]))
              for name, v in got.items()}
    return values, frames


def _write_preview(plan, output_dir: Path, codec: str, fps: float) -> Path:
    from renderer.image_io import read_image
    from renderer.video import write_movie
    first = plan[0][0]
    name = re.sub(r"[._-]?\d+$", "", first.stem) or first.stem
    path = output_dir / f"{name}.{'mov' if codec == 'prores' else 'mp4'}"
    write_movie((read_image(out).rgb for out, _ in plan), path, fps=fps, codec=codec)
    return path
