"""Entry points of the desktop compositor: ``neucomp gui`` (:func:`run_gui`)
and ``neucomp bench gui`` (:func:`bench_gui`)."""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

EXIT_USAGE = 2


def _has_display() -> bool:
    return bool(os.environ.get("QT_QPA_PLATFORM") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _application(argv0: str = "neucomp"):
    from PySide6.QtWidgets import QApplication
    app = QApplication.instance()
    if app is None:
        app = QApplication([argv0])
    app.setApplicationName("Neucomp")
    app.setOrganizationName("Neucomp")
    app.setApplicationVersion("0.1.0")
    from .theme import apply_theme
    apply_theme(app)
    return app


def _offer_recovery(window) -> bool:
    from PySide6.QtWidgets import QMessageBox
    from .autosave import find_recoverable
    entries = find_recoverable()
    if not entries:
        return False
    entry = entries[0]
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(entry.get("saved_at", 0)))
    name = Path(entry["graph_path"]).name if entry.get("graph_path") else "an untitled graph"
    answer = QMessageBox.question(
        window, "Recover unsaved work",
        f"Neucomp did not close properly last time. Recover the unsaved changes to {name} autosaved at {when}?",
        QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No, QMessageBox.StandardButton.Yes)
    if answer == QMessageBox.StandardButton.Yes:
        return window.recover(entry)
    from .autosave import discard
    discard(entry)
    return False


def run_gui(argv: list[str]) -> int:
    """Start the compositor.

    Parameters
    ----------
    argv : list of str
        ``[FILE ...] [--demo]``: photos, objects and a graph file to open
        (by suffix); ``--demo`` opens the demo photo with the default graph
        and, when the graph has an object node, an object placed.

    Returns
    -------
    int
        The exit status: 0 normally, 2 for bad arguments or no display.
    """
    parser = argparse.ArgumentParser(prog="neucomp gui", description="The Neucomp desktop compositor.")
    parser.add_argument("files", nargs="*", metavar="FILE", help="photo, object (OBJ/PLY/STL/OFF/GLB) or graph file")
    parser.add_argument("--demo", action="store_true", help="the demo photo with the default graph and an object")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) and EXIT_USAGE
    if not _has_display():
        print("neucomp gui: no display to open a window on (DISPLAY is not set). Run it in a desktop session, "
              "under `xvfb-run -a neucomp gui`, or with QT_QPA_PLATFORM=offscreen.", file=sys.stderr)
        return EXIT_USAGE
    app = _application()
    from renderer.numba_cache import warm_frame_kernels_in_background
    from .errors_ui import install_excepthook
    from .scene import classify_file
    from .window import MainWindow
    warm_frame_kernels_in_background()      # beside the window's start, not in its first frame
    install_excepthook()
    window = MainWindow()
    window.show()
    recovered = _offer_recovery(window)
    if not recovered:
        graphs = [f for f in args.files if classify_file(f) == "graph"]
        if not (graphs and window.open_graph(graphs[0], ask=False)):
            window.load_template(demo=args.demo)
        rest = [f for f in args.files if f not in graphs[:1]]
        if rest:
            window.open_files(rest)
        window.doc.undo_stack.setClean()
    shot = os.environ.get("NEUCOMP_SCREENSHOT")
    if shot:
        _schedule_screenshot(window, shot)
    return int(app.exec())


def _schedule_screenshot(window, path: str) -> None:
    """Save a screenshot of the window once the first evaluation has been
    shown, then quit (``NEUCOMP_SCREENSHOT=PATH``; the tests use it)."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication
    start = time.monotonic()
    timer = QTimer(window)

    def check() -> None:
        done = window.last_result is not None and window.last_result.full and not window.service.busy
        if done or time.monotonic() - start > 60:
            timer.stop()
            QTimer.singleShot(400, shoot)

    def shoot() -> None:
        window.grab().save(path)
        window.doc.undo_stack.setClean()
        window.close()
        QApplication.instance().quit()

    timer.timeout.connect(check)
    timer.start(100)


class _Shown(NamedTuple):
    """What ``bench gui`` keeps of a delivered frame (its layers go with the frame)."""
    report: object
    proxy: int
    remote: bool


def bench_gui(duration_s: float = 4.0, rate_hz: float = 60.0, size: tuple[int, int] | None = None) -> dict:
    """Two scripted drags of the object across the demo photo (1280×720, or resized to ``size``).

    Mouse-move events at ``rate_hz`` go to the viewer for ``duration_s``
    seconds; each moves the object along the floor (one undo step per
    drag).  ``fps`` is the number of composites the viewer received per
    second of dragging (evaluation on the worker thread, coalesced to the
    newest position, plus conversion and display).  The first drag runs as
    the app does by default, with View > Proxy While Dragging on (frames at
    half resolution or less, :meth:`app.window.MainWindow.drag_proxy`); the second at full
    resolution.  ``size`` (W, H): the demo photo is resized to it first
    (bilinear; the demo's camera keeps its field of view), as a change of the
    photo node's path, one more undo step.

    Returns
    -------
    dict with the proxy drag's ``fps``, ``frames``, ``seconds``, ``moves``,
    ``eval_ms_mean``, ``stages_ms`` (mean per node over the frames that ran
    it), ``stage_runs`` (how many frames ran each node) and ``proxy_frames`` (frames shown at the proxy scale),
    ``proxy_eval_ms_mean`` (the evaluation of the proxy frames alone), ``engine_process_frames``
    (frames evaluated in the engine's own process, :mod:`nodes.engine_process`; the drag starts
    once it is primed) and ``engine_process_cpu_ms_per_frame``, ``settle_ms`` (from the
    mouse's release to the full-resolution frame on screen; 0 when the last frame was one),
    ``settle_eval_ms`` and ``settle_stages_ms`` (that frame's evaluation and its nodes that ran), ``proxy`` (the
    scale), ``full_resolution`` (the same figures for the full-resolution
    drag) and ``fps_full_resolution``, ``image``, ``graph``, ``undo_steps``
    (2: each drag is one step), ``engine_process_rss_mb`` (its resident memory after the
    drags, None without it), ``cpu_count`` and ``load_average_1min``
    (other work on the machine lowers the figures), and ``speed_probe_ms`` with its
    ``_before`` and ``_after`` (:func:`benchmarks.machine_speed.probe_pair`, around the two
    drags: how fast the machine was).

    Raises
    ------
    renderer.errors.NotBuiltError
        When no bundled graph has an object node to drag (the renderer of
        issue 3 is not built).
    """
    from renderer.errors import NeucompError, NotBuiltError
    if not _has_display():
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    app = _application("neucomp-bench")
    from PySide6.QtCore import QEventLoop, QPointF, QTimer
    from nodes.graph_file import load_graph
    from resources import RESOURCES_DIR
    from . import scene
    from .gestures import send_mouse
    from .window import MainWindow
    from benchmarks.process_cost import rss_mb

    graph_path = None
    for name in ("default.json", "raw.json"):
        p = RESOURCES_DIR / "graphs" / name
        if p.exists() and scene.object_node(load_graph(p)) is not None and scene.camera_node(load_graph(p)):
            graph_path = p
            break
    if graph_path is None:
        raise NotBuiltError("no bundled graph has an object and a camera node to drag (the PRT renderer, "
                            "issue #3, is not built)")
    window = MainWindow(autosave=False)
    window.resize(1600, 960)
    window.show()
    window.load_template(graph_path, demo=True)
    if not window.service.wait_idle(300):
        raise NeucompError("bench gui: the first evaluation of the demo did not finish in 300 s")
    if window.last_result is not None and window.last_result.error:
        raise NeucompError(f"bench gui: the demo graph failed: {window.last_result.error}")
    resized = None
    if size is not None:
        resized = _bench_photo_size(window, size)
    canvas = window.viewer.canvas
    app.processEvents()
    w, h = canvas.geometry_size()
    cam = scene.photo_camera(window.doc.graph)
    x0, y0, _, _ = window.placement.object_position()
    here = scene.floor_to_pixel(cam, x0, y0, w, h)
    if here is None or not (0 <= here[0] < w and 0 <= here[1] < h):
        here = (w / 2, h * 0.75)
    # a figure of eight on the floor around the start, in photo pixels
    amp_x, amp_y = w * 0.18, h * 0.08

    def point(t: float) -> QPointF:
        col = here[0] + amp_x * math.sin(2 * math.pi * t / 2.0)
        row = here[1] + amp_y * math.sin(4 * math.pi * t / 2.0)
        return canvas.photo_to_widget(col, min(max(row, 0.0), h - 1.0))

    def drag(proxy: bool) -> dict:
        window.proxy_while_dragging = proxy        # not saved: the user's setting stays
        stages: dict[str, list[float]] = {}
        # (time, report, proxy scale, made in the engine process) of each frame delivered: not the
        # result itself, whose layers would keep every frame's buffers from being recycled
        # (renderer.frame_buffers), as no window does
        shown: list = []

        def record(res) -> None:
            shown.append((time.perf_counter(), _Shown(res.report, res.proxy, res.remote)))
            for n, r in res.report.runs.items():
                if not r.cached:
                    stages.setdefault(n, []).append(r.time_ms)

        from benchmarks.process_cost import child_cpu_s, per_frame, snapshot
        if proxy:       # the engine process, started and primed as a first drag would
            window.service.worker.prepare_engine(window.doc.copy_graph(), window.service.primary,
                                                 window.drag_proxy())
        engine = window.service.worker.engine if window.service.worker.wait_engine(120) else None
        child = engine.pid if engine is not None else None
        start_frames = window.service.delivered
        window.service.result_ready.connect(record)
        before, child_before = snapshot(), child_cpu_s(child)
        send_mouse(canvas, "press", point(0.0))
        t0 = time.perf_counter()
        moves = 0
        timer = QTimer()

        def tick() -> None:
            nonlocal moves
            send_mouse(canvas, "move", point(time.perf_counter() - t0))
            moves += 1

        timer.timeout.connect(tick)
        timer.start(max(1, int(1000 / rate_hz)))
        # Qt's own event loop, as the app runs (a processEvents/sleep poll here would wake
        # the GUI thread a thousand times a second and take the GIL from the worker each time)
        loop = QEventLoop()
        QTimer.singleShot(max(1, int(duration_s * 1000.0)), loop.quit)
        loop.exec()
        timer.stop()
        elapsed = time.perf_counter() - t0
        frames = window.service.delivered - start_frames
        cost = per_frame(before, snapshot(), frames)      # the GUI, the worker and their threads
        if child is not None:
            cost["engine_process_cpu_ms_per_frame"] = round((child_cpu_s(child) - child_before) * 1000.0
                                                            / max(1, frames), 2)
        released = time.perf_counter()
        send_mouse(canvas, "release", point(elapsed))
        window.service.wait_idle(60)
        app.processEvents()
        window.service.result_ready.disconnect(record)
        evals = [res.report.total_ms for _, res in shown]
        scales = [res.proxy for _, res in shown]
        settled = next(((t, res) for t, res in shown if t >= released and res.proxy <= 1), None)
        settle = (settled[0] - released) * 1000.0 if settled else (0.0 if shown and scales[-1] <= 1 else None)
        settle_stages = {n: round(r.time_ms, 1) for n, r in settled[1].report.runs.items()
                         if not r.cached} if settled else {}
        proxy_evals = [ms for ms, scale in zip(evals, scales) if scale > 1]
        return {"fps": round(frames / elapsed, 2), "frames": frames, "seconds": round(elapsed, 3), "moves": moves,
                "eval_ms_mean": round(sum(evals) / len(evals), 2) if evals else None,
                "proxy_eval_ms_mean": round(sum(proxy_evals) / len(proxy_evals), 2) if proxy_evals else None,
                "settle_ms": None if settle is None else round(settle, 1),
                "settle_stages_ms": settle_stages,
                "settle_eval_ms": round(settled[1].report.total_ms, 1) if settled else None,
                "stages_ms": {n: round(sum(v) / len(v), 2) for n, v in stages.items()},
                "stage_runs": {n: len(v) for n, v in stages.items()},
                "proxy_frames": sum(1 for x in scales if x > 1),
                "engine_process_frames": sum(res.remote for _, res in shown), **cost}

    from benchmarks.machine_speed import probe_pair, speed_probe
    saved = window.proxy_while_dragging
    probe_before = speed_probe()
    with_proxy = drag(True)
    full = drag(False)
    probe = probe_pair(probe_before, speed_probe())
    window.proxy_while_dragging = saved
    result = {
        **with_proxy, "proxy": window.drag_proxy(),
        "full_resolution": full, "fps_full_resolution": full["fps"],
        "image": f"{w}x{h}", "graph": graph_path.name, "undo_steps": window.doc.undo_stack.count(),
        "cpu_count": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2), **probe,
        "engine_process_rss_mb": rss_mb(None if window.service.worker.engine is None
                                        else window.service.worker.engine.pid),
    }
    window.doc.undo_stack.setClean()
    window.hide()
    window.deleteLater()
    app.processEvents()
    if resized is not None:
        resized.cleanup()
    return result


def _bench_photo_size(window, size: tuple[int, int]):
    """Set the bench graph's photo to the demo photo resized to ``size`` (one undo step) and
    wait for its evaluation; the temporary folder holding it (clean it up after)."""
    import tempfile
    from benchmarks.pipeline import resized_photo
    from renderer.errors import NeucompError
    from resources import RESOURCES_DIR
    from .commands import SetParamsCommand
    if "photo" not in window.doc.graph.nodes:
        raise NeucompError("bench gui --size: the bench graph has no 'photo' node")
    folder = tempfile.TemporaryDirectory(prefix="neucomp-bench-gui-")
    path = resized_photo(str(RESOURCES_DIR / "demo" / "photo.png"), size, folder.name)
    window.doc.execute(SetParamsCommand(window.doc.graph, "photo", {"path": path}, "Bench photo size"))
    if not window.service.wait_idle(300):
        raise NeucompError(f"bench gui: the {size[0]}x{size[1]} photo's first evaluation did not finish in 300 s")
    if window.last_result is not None and window.last_result.error:
        raise NeucompError(f"bench gui: the {size[0]}x{size[1]} photo failed: {window.last_result.error}")
    return folder


def print_bench_gui(f: dict) -> None:
    """Human-readable output of :func:`bench_gui`."""
    full = f["full_resolution"]
    print(f"scripted drag on {f['image']} ({f['graph']})")
    print(f"  proxy 1/{f['proxy']} while dragging (the default): {f['fps']:.1f} fps "
          f"({f['frames']} frames in {f['seconds']:.1f} s, {f['proxy_frames']} at the proxy scale)")
    print(f"  full resolution: {full['fps']:.1f} fps ({full['frames']} frames in {full['seconds']:.1f} s)")
    if f.get("proxy_eval_ms_mean") is not None:
        settle = f.get("settle_ms")
        print(f"  proxy frames evaluated in {f['proxy_eval_ms_mean']:.1f} ms on average; the full-resolution "
              f"frame {'on screen ' + format(settle, '.0f') + ' ms after the release' if settle is not None else 'never came'}")
    for label, d in (("proxy", f), ("full", full)):
        stages = ", ".join(f"{n} {ms:.1f}" for n, ms in d["stages_ms"].items() if ms >= 0.5)
        print(f"  {label} drag, ms per node: {stages}")
        if d.get("cpu_ms_per_frame") is not None:
            print(f"  {label} drag, the process a frame: {d['cpu_ms_per_frame']:.1f} ms of CPU, "
                  f"{d['minor_faults_per_frame']:.0f} minor page faults")
        if d.get("engine_process_frames"):
            print(f"  {label} drag, {d['engine_process_frames']} of {d['frames']} frames in the engine process "
                  f"({d.get('engine_process_cpu_ms_per_frame', 0.0):.1f} ms of its CPU a frame)")
    print(f"  1-minute load {f['load_average_1min']:.2f} (other work on the cores lowers the figures)")
    if f.get("speed_probe_ms") is not None:
        print(f"  machine speed probe before/after: {f['speed_probe_ms_before']:.1f} / {f['speed_probe_ms_after']:.1f} ms "
              f"(benchmarks/machine_speed.py: larger is a slower machine right now)")
    if "machine" in f:
        print(f"  machine: {f['machine']}")


if __name__ == "__main__":
    sys.exit(run_gui(sys.argv[1:]))
