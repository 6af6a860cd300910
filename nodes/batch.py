"""Batch replay: apply a saved graph to many photos (``neucomp run``)."""
from __future__ import annotations

import glob
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from renderer.errors import InputError, NeucompError

from .errors import GraphError
from .evaluate import Evaluator
from .graph import Graph
from .types import PortType

OUTPUT_FORMATS = ("png", "jpg", "tif", "exr")


@dataclass
class BatchResult:
    """What a batch run did: written files per photo and failures with their message."""

    written: dict[str, list[str]] = field(default_factory=dict)
    failures: list[tuple[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures


def expand_inputs(patterns: Iterable[str]) -> tuple[list[Path], list[tuple[str, str]]]:
    """Photos named by paths and glob patterns, in the given order, each once.

    Returns ``(photos, problems)``: a pattern that matches nothing and a path
    that does not exist are problems (reported as failures), not exceptions.
    """
    photos: list[Path] = []
    problems: list[tuple[str, str]] = []
    seen: set[Path] = set()
    for pattern in patterns:
        if glob.has_magic(pattern):
            matches = sorted(Path(m) for m in glob.glob(os.path.expanduser(pattern), recursive=True))
            matches = [m for m in matches if m.is_file()]
            if not matches:
                problems.append((pattern, "the pattern matches no file"))
        else:
            matches = [Path(os.path.expanduser(pattern))]
        for m in matches:
            r = m.resolve()
            if r not in seen:
                seen.add(r)
                photos.append(m)
    return photos, problems


def parse_assignment(text: str) -> tuple[str, str, Any]:
    """``NODE.PARAM=VALUE`` → (node, param, value); the value is JSON when it
    parses as JSON (numbers, lists, true/false), otherwise a plain string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise GraphError(f"--set {text!r}: expected NODE.PARAM=VALUE")
    target, raw = text.split("=", 1)
    node, param = target.split(".", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return node.strip(), param.strip(), value


def apply_assignments(graph: Graph, assignments: Iterable[str]) -> None:
    """Apply ``--set`` assignments; an unknown node or parameter, or a value
    out of range, raises GraphError naming it."""
    for text in assignments:
        node, param, value = parse_assignment(text)
        if node not in graph.nodes:
            raise GraphError(f"--set {text!r}: the graph has no node '{node}' (nodes: {', '.join(sorted(graph.nodes))})")
        try:
            graph.set_param(node, param, value)
        except GraphError as exc:
            raise GraphError(f"--set {text!r}: {exc}") from None


def find_input_node(graph: Graph, node_id: str | None = None) -> str:
    """The load-image node whose path each photo replaces: ``node_id`` when
    given, else the node ``photo``, else the only ``load_image`` node."""
    if node_id is not None:
        if node_id not in graph.nodes or graph.nodes[node_id].type != "load_image":
            raise GraphError(f"--input-node '{node_id}' is not a load_image node of the graph")
        return node_id
    loaders = sorted(i for i, n in graph.nodes.items() if n.type == "load_image")
    if "photo" in loaders:
        return "photo"
    if len(loaders) == 1:
        return loaders[0]
    if not loaders:
        raise GraphError("the graph has no load_image node to feed the photos into")
    raise GraphError(f"the graph has several load_image nodes ({', '.join(loaders)}): choose one with --input-node")


def find_result(graph: Graph) -> tuple[str, str]:
    """The port whose image is the graph's result: the input of the first
    viewer node (by id)."""
    viewers = sorted(i for i, n in graph.nodes.items() if n.type == "viewer")
    if not viewers:
        raise GraphError("the graph has no viewer node, so it has no result image to write")
    links = graph.inputs_of(viewers[0])
    if "image" not in links:
        raise GraphError(f"the viewer node '{viewers[0]}' is not connected")
    return links["image"]


def _unique_stem(path: Path, used: set[str]) -> str:
    stem, k = path.stem, 2
    while stem in used:
        stem, k = f"{path.stem}_{k}", k + 1
    used.add(stem)
    return stem


def replay(graph: Graph, photos: list[Path], output_dir: Path, *, layers: bool = False, fmt: str = "png",
           input_node: str | None = None, progress: Callable[[Iterable], Iterable] | None = None,
           evaluator: Evaluator | None = None) -> BatchResult:
    """Run ``graph`` once per photo and write ``<stem>.<fmt>`` (and, with
    ``layers``, ``<stem>.exr``) into ``output_dir``.

    A photo that fails is recorded in ``BatchResult.failures`` and skipped;
    the others finish.  One evaluator serves all photos, so nodes that do not
    depend on the photo (object loading, PRT precomputation) run once.
    Save Image nodes of the graph are not run: batch replay names its outputs.
    """
    from renderer.image_io import write_image

    if fmt not in OUTPUT_FORMATS:
        raise InputError(f"--format {fmt!r}: choose one of {', '.join(OUTPUT_FORMATS)}")
    input_id = find_input_node(graph, input_node)
    result_port = find_result(graph)
    exporters = sorted(i for i, n in graph.nodes.items() if n.type == "export_stack")
    output_dir = output_dir.resolve()   # node paths resolve against the graph's folder, not the cwd
    output_dir.mkdir(parents=True, exist_ok=True)
    evaluator = evaluator or Evaluator(graph)
    result = BatchResult()
    used: set[str] = set()
    iterator = progress(photos) if progress else photos
    for photo in iterator:
        stem = _unique_stem(photo, used)
        try:
            if not photo.exists():
                raise InputError(f"{photo}: no such file")
            graph.set_param(input_id, "path", str(photo.resolve()))
            written: list[str] = []
            out_path = output_dir / f"{stem}.{fmt}"
            if layers and exporters:
                stacks = {ex: output_dir / (f"{stem}.exr" if len(exporters) == 1 else f"{stem}_{ex}.exr")
                          for ex in exporters}
                for ex, stack_path in stacks.items():
                    graph.set_param(ex, "path", str(stack_path))
                values = evaluator.evaluate([result_port, *exporters])
                written += [str(p) for p in stacks.values()]
            else:
                values = evaluator.evaluate([result_port])
            image = values[result_port]
            write_image(out_path, image)
            written.insert(0, str(out_path))
            if layers and not exporters:
                stack_path = output_dir / f"{stem}.exr"
                _write_default_stack(evaluator, image, stack_path)
                written.append(str(stack_path))
            result.written[str(photo)] = written
        except NeucompError as exc:
            result.failures.append((str(photo), str(exc)))
    return result


def _write_default_stack(evaluator: Evaluator, composite: np.ndarray, path: Path) -> None:
    """A stack of every image-like output evaluated for this photo, named
    ``<node>_<port>``, with the composite as the default layer."""
    from renderer.layer_stack import write_layer_stack
    from .graph_file import graph_to_dict
    graph = evaluator.graph
    layers: dict[str, np.ndarray] = {"composite": composite}
    for node_id in graph.topological_order():
        if node_id not in evaluator.last_report.runs:
            continue
        outputs = evaluator.last_values.get(node_id, {})
        for port in graph.nodes[node_id].schema.outputs:
            v = outputs.get(port.name)
            if port.type in (PortType.IMAGE, PortType.MASK, PortType.FEATURES) and isinstance(v, np.ndarray) \
                    and v.shape[:2] == composite.shape[:2]:
                layers[f"{node_id}_{port.name}"] = v
    write_layer_stack(path, layers, {"generator": "neucomp run", "graph": graph_to_dict(graph)},
                      default_layer="composite")
