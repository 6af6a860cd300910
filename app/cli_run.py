"""``neucomp run`` and ``neucomp demo``: batch replay from the command line
(``neucomp nodes`` is :mod:`app.cli_nodes`).  Imports no Qt and no torch."""
from __future__ import annotations

import sys
from pathlib import Path

from nodes.batch import expand_inputs, replay
from nodes.run_options import apply_assignments
from nodes.graph_file import load_graph
from resources import RESOURCES_DIR

DEFAULT_GRAPH = RESOURCES_DIR / "graphs" / "default.json"
DEMO_PHOTO = RESOURCES_DIR / "demo" / "photo.png"


def _progress(quiet: bool):
    if quiet:
        return None
    from tqdm import tqdm
    return lambda photos: tqdm(photos, desc="photos", unit="photo", file=sys.stderr, dynamic_ncols=True)


class _NodeMessages:
    """While a replay runs: each object node's notes (its units and size notes,
    an open mesh) printed once to stderr as ``note: <node>: <text>``, and a
    progress bar for long work in a node run (an object's PRT precomputation,
    :data:`nodes.events.progress_events`) unless ``quiet``."""

    def __init__(self, graph, evaluator, quiet: bool) -> None:
        from nodes.events import progress_events
        self.graph = graph
        self.evaluator = evaluator
        self.quiet = quiet
        self.seen: set[tuple[str, str]] = set()
        self.bars: dict[int, object] = {}
        self._unsubscribe = [graph.events.subscribe(self._on_output), progress_events.subscribe(self._on_progress)]

    def close(self) -> None:
        for off in self._unsubscribe:
            off()
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()

    def _write(self, text: str) -> None:
        from tqdm import tqdm
        tqdm.write(text, file=sys.stderr)

    def _on_output(self, event) -> None:
        node = self.graph.nodes.get(event.node_id)
        if event.kind != "output_changed" or node is None or node.type != "object":
            return
        run = self.evaluator.last_report.runs.get(event.node_id)
        for note in (run.notes if run is not None else ()):
            if (event.node_id, note) not in self.seen:
                self.seen.add((event.node_id, note))
                self._write(f"note: {event.node_id}: {note}")

    def _on_progress(self, event) -> None:
        if event.kind != "node_progress" or self.quiet:
            return
        from tqdm import tqdm
        d = event.detail
        key = id(d["cancel"].__self__) if hasattr(d["cancel"], "__self__") else event.node_id
        bar = self.bars.get(key)
        if bar is None:
            if d["done"]:
                return
            bar = self.bars[key] = tqdm(total=100, desc=f"{event.node_id}: {d['what']}", file=sys.stderr,
                                        dynamic_ncols=True, leave=False,
                                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}{postfix}")
        bar.n = round(100.0 * d["fraction"], 1)
        bar.set_postfix_str(d["stage"], refresh=False)
        bar.refresh()
        if d["done"]:
            bar.close()
            del self.bars[key]


def _report(result, output_dir: Path) -> int:
    for photo, files in result.written.items():
        print(f"{photo} → {', '.join(files)}")
    n_ok, n_bad = len(result.written), len(result.failures)
    print(f"{n_ok} photo(s) written to {output_dir}, {n_bad} failed", file=sys.stderr)
    for photo, message in result.failures:
        print(f"  FAILED {photo}: {message}", file=sys.stderr)
    return 0 if n_bad == 0 else 1


def add_run_arguments(subparsers):
    """Add the ``run`` subcommand; return its parser."""
    run = subparsers.add_parser("run", help="replay a saved graph over photos", description="Apply a saved graph "
                                "to many photos: writes <stem>.<format> per photo and, with --layers, <stem>.exr.")
    run.add_argument("graph", help="graph file (JSON)")
    run.add_argument("--input", "-i", nargs="+", required=True, metavar="PHOTO",
                     help="photos, glob patterns, frame patterns (shot.####.exr, shot.%%04d.png) or videos")
    run.add_argument("--output", "-o", required=True, metavar="DIR", help="output folder (created if missing)")
    run.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                     help="set a parameter before running (JSON values: 120, [1,2], true); repeatable")
    run.add_argument("--layers", action="store_true", help="also write the EXR layer stack per photo")
    run.add_argument("--float-layers", action="store_true",
                     help="store every layer of the stacks as 32-bit float (default: 16-bit half where the values "
                          "fit, the id layer float; sets every Export Layer Stack node's precision to float)")
    run.add_argument("--layer-names", choices=["descriptive", "letters"], default=None,
                     help="the stacks' layer names: descriptive (background, shadow, reflection, colour, matte, "
                          "reflection_mask, colour_sh3, ...) or letters (the paper's B, S, R, C, A, M, C_sh3, ...); "
                          "sets every Export Layer Stack node's layer_names (default: the nodes' own; graphs saved "
                          "before node version 3 have letters)")
    run.add_argument("--format", default="png", choices=["png", "jpg", "tif", "exr"], help="composite format")
    run.add_argument("--input-node", metavar="ID", help="the load_image node the photos go into (default: 'photo')")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    from datagen.executor import add_executor_arguments     # light: no Ray until --executor ray runs
    add_executor_arguments(run, "photo")
    from .cli_shot import add_shot_arguments
    add_shot_arguments(run)
    return run


def add_demo_arguments(subparsers):
    """Add the ``demo`` subcommand; return its parser."""
    demo = subparsers.add_parser("demo", help="run the default graph on the bundled demo photo, headless")
    demo.add_argument("--output", "-o", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    return demo


def layer_precision(args) -> str | None:
    """The stacks' precision ``--float-layers`` asks for (None: the default and the nodes' own).

    Raises
    ------
    InputError
        ``--float-layers`` without ``--layers``.
    """
    if not getattr(args, "float_layers", False):
        return None
    if not args.layers:
        from renderer.errors import InputError
        raise InputError("--float-layers: it says how the layer stacks are stored; add --layers to write them")
    return "float"


def layer_names(args) -> str | None:
    """The stacks' layer names ``--layer-names`` asks for (None: the nodes' own).

    Raises
    ------
    InputError
        ``--layer-names`` without ``--layers``.
    """
    value = getattr(args, "layer_names", None)
    if value is not None and not args.layers:
        from renderer.errors import InputError
        raise InputError("--layer-names: it says how the layer stacks name their layers; add --layers to write them")
    return value


def cmd_run(args) -> int:
    from renderer.numba_cache import warm_frame_kernels_in_background
    from .cli_shot import cmd_run_shot, wants_shot
    warm_frame_kernels_in_background()      # beside reading the graph and the first photo
    if wants_shot(args):          # frame patterns, videos, --frames, --stable-lighting, --movie
        return cmd_run_shot(args)
    graph = load_graph(args.graph)
    apply_assignments(graph, args.set)
    photos, problems = expand_inputs(args.input)
    output_dir = Path(args.output)
    if output_dir.exists() and not output_dir.is_dir():
        from renderer.errors import InputError
        raise InputError(f"--output {output_dir}: exists and is not a folder")
    from nodes.evaluate import Evaluator
    evaluator = Evaluator(graph)
    messages = _NodeMessages(graph, evaluator, args.quiet)
    try:
        from datagen.executor import spec_from_args
        result = replay(graph, photos, output_dir, layers=args.layers, fmt=args.format,
                        input_node=args.input_node, progress=_progress(args.quiet), evaluator=evaluator,
                        executor=spec_from_args(args), layer_precision=layer_precision(args),
                        layer_names=layer_names(args))
    finally:
        messages.close()
    result.failures[:0] = problems
    return _report(result, output_dir)


def cmd_demo(args) -> int:
    """``make run`` without a display: the default graph on the demo photo,
    composite and layer stack written to --output."""
    from app.scene import use_demo_camera
    graph = load_graph(DEFAULT_GRAPH)
    use_demo_camera(graph)     # the demo photo's camera is known (resources/demo/demo.json)
    bypassed = sorted(i for i, n in graph.nodes.items() if n.bypass)
    output_dir = Path(args.output)
    result = replay(graph, [DEMO_PHOTO], output_dir, layers=True, progress=None)
    code = _report(result, output_dir)
    if bypassed:
        print(f"note: bypassed in the default graph: {', '.join(bypassed)} (see resources/models/README.md)",
              file=sys.stderr)
    return code
