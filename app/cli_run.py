"""``neucomp run``, ``neucomp demo`` and ``neucomp nodes``: batch replay from the
command line.  Imports no Qt and no torch."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from nodes.batch import apply_assignments, expand_inputs, replay
from nodes.graph_file import load_graph
from nodes.registry import all_schemas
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


def cmd_run(args) -> int:
    from .cli_shot import cmd_run_shot, wants_shot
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
        result = replay(graph, photos, output_dir, layers=args.layers, fmt=args.format,
                        input_node=args.input_node, progress=_progress(args.quiet), evaluator=evaluator)
    finally:
        messages.close()
    result.failures[:0] = problems
    return _report(result, output_dir)


def cmd_demo(args) -> int:
    """The main job of ``make run`` until the desktop app exists: the default
    graph on the demo photo, composite and layer stack written to --output."""
    graph = load_graph(DEFAULT_GRAPH)
    types = {n.type for n in graph.nodes.values()}
    waiting = [what for node_type, what in (("prt_render", "the PRT renderer (issue #3)"),
                                            ("shadow_net", "the trained networks (issue #5)"))
               if node_type not in types]
    bypassed = sorted(i for i, n in graph.nodes.items() if n.bypass)
    output_dir = Path(args.output)
    result = replay(graph, [DEMO_PHOTO], output_dir, layers=True, progress=None)
    code = _report(result, output_dir)
    if waiting:
        print("note: the default graph runs without " + " and ".join(waiting)
              + " (raw shadow and raw reflection instead, paper Table 2); what exists ran.", file=sys.stderr)
    if bypassed:
        print(f"note: bypassed in the default graph: {', '.join(bypassed)} (see resources/models/README.md)",
              file=sys.stderr)
    return code


def cmd_nodes(args) -> int:
    schemas = all_schemas()
    if args.json:
        print(json.dumps([{
            "type": s.type_id, "title": s.title, "category": s.category, "version": s.version,
            "description": s.description,
            "inputs": [{"name": p.name, "type": p.type.value, "optional": p.optional, "description": p.description}
                       for p in s.inputs],
            "outputs": [{"name": p.name, "type": p.type.value, "description": p.description} for p in s.outputs],
            "params": [p.to_dict() for p in s.params], "bypass": dict(s.bypass)} for s in schemas], indent=2))
        return 0
    for s in schemas:
        print(f"{s.type_id} (v{s.version}, {s.category}): {s.description}")
        for p in s.inputs:
            print(f"   in  {p.name}: {p.type.value}{' (optional)' if p.optional else ''} — {p.description}")
        for p in s.outputs:
            print(f"   out {p.name}: {p.type.value} — {p.description}")
        for p in s.params:
            rng = f" [{p.minimum}, {p.maximum}]" if p.minimum is not None or p.maximum is not None else ""
            ch = f" {{{', '.join(p.choices)}}}" if p.choices else ""
            print(f"   param {p.name} ({p.kind}{rng}{ch}) = {p.default!r} — {p.description}")
    return 0
