"""Batch replay: apply a saved graph to many photos (``neucomp run``)."""
from __future__ import annotations

import glob
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from renderer.errors import InputError, NeucompError

from .errors import GraphError
from .evaluate import Evaluator
from .graph import Graph
from .run_options import (apply_assignments, check_layer_names, check_layer_precision,  # noqa: F401
                          exporter_params, parse_assignment)
from .types import PortType

OUTPUT_FORMATS = ("png", "jpg", "tif", "exr")

#: Temporary names of renderer.atomic.atomic_path for the files a batch writes:
#: ``.<final>.tmp-<8 characters>.<ext>`` and the earlier ``tempfile.mkstemp``
#: naming ``.<final>.<8 characters>.<ext>``.
_TEMPORARY = re.compile(r"\.(?P<final>.+\.(?P<ext>png|jpg|tif|exr))\.(tmp-)?[a-z0-9_]{8}\.(?P=ext)")


@dataclass
class BatchResult:
    """What a batch run did: written files per photo and failures with their message."""

    written: dict[str, list[str]] = field(default_factory=dict)
    failures: list[tuple[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when no photo failed."""
        return not self.failures


def expand_inputs(patterns: Iterable[str]) -> tuple[list[Path], list[tuple[str, str]]]:
    """Photos named by paths and glob patterns, in the given order, each once.

    Parameters
    ----------
    patterns : iterable of str
        Paths and glob patterns (``~`` expanded, ``**`` recursive).

    Returns
    -------
    photos : list of Path
        Each file once (by resolved path), in the order given; a plain path
        is kept even if it does not exist (the batch reports it).
    problems : list of (str, str)
        Patterns that match no file, with the reason (reported as failures,
        not raised).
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


def find_input_node(graph: Graph, node_id: str | None = None) -> str:
    """The load-image node whose path each photo replaces.

    Parameters
    ----------
    graph : Graph
    node_id : str, optional
        The node asked for (``--input-node``).

    Returns
    -------
    str
        ``node_id`` when given, else the node ``photo``, else the only
        ``load_image`` node.

    Raises
    ------
    GraphError
        ``node_id`` is not a load_image node, or there is none or several
        without one named ``photo``.
    """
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
    """The port whose image is the graph's result.

    Parameters
    ----------
    graph : Graph

    Returns
    -------
    (node, port) : (str, str)
        The output connected to the first viewer node (by id).

    Raises
    ------
    GraphError
        The graph has no viewer, or it is not connected.
    """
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
           evaluator: Evaluator | None = None, executor=None, layer_precision: str | None = None,
           layer_names: str | None = None) -> BatchResult:
    """Run ``graph`` once per photo and write ``<stem>.<fmt>`` (and, with
    ``layers``, ``<stem>.exr``) into ``output_dir``.

    A photo that fails, for whatever reason (a bad file, a node error, an
    exception from a bug, ``MemoryError``), is recorded in
    ``BatchResult.failures`` with its message and skipped; the others finish.
    Only ``KeyboardInterrupt`` and ``SystemExit`` stop the batch.  One
    evaluator serves all photos, so nodes that do not depend on the photo
    (object loading, PRT precomputation) run once.  Save Image nodes of the
    graph are not run: batch replay names its outputs.

    The output folder is held under :func:`renderer.folder_lock.folder_lock`
    for the run (a second run into the same folder is refused), and before
    the first photo the temporary files that an interrupted earlier run left
    there (:func:`remove_stale_temporaries`) are removed.

    Parameters
    ----------
    graph : Graph
        The graph; its input node's ``path`` (and export nodes' ``path``) are
        set per photo.
    photos : list of Path
        The photos, in order.
    output_dir : Path
        Output folder, created if missing.
    layers : bool
        Also write a layer stack per photo.
    fmt : str
        Composite format, one of :data:`OUTPUT_FORMATS`.
    input_node : str, optional
        The ``load_image`` node the photos go into (:func:`find_input_node`).
    progress : callable, optional
        Wraps the photo list (a progress bar).
    evaluator : Evaluator, optional
        Evaluator to use (a new one by default).
    executor : datagen.executor.ExecutorSpec, optional
        ``kind`` ``ray``: one Ray task per photo (:func:`replay_task`), each
        worker with an evaluator of its own, writing its files into
        ``output_dir`` as this process would (atomically: temporary name and
        rename), so the photos and ``output_dir`` must be on storage every
        node sees at the same paths; this process holds the folder's lock.
        ``shard``: only the photos ``k`` (in order) with ``k % N == I``.
        Default: every photo here, in this process.
    layer_precision : str, optional
        How the stacks store their layers
        (:data:`renderer.layer_stack.PRECISIONS`): the default stack's
        precision (``auto`` when None) and, when given, every Export Layer
        Stack node's ``precision`` for the run (put back after it).
    layer_names : str, optional
        ``descriptive`` or ``letters`` (:data:`renderer.layer_stack.LAYER_NAME_SCHEMES`):
        every Export Layer Stack node's ``layer_names`` for the run (put back
        after it); None: the nodes' own.  The default stack (a graph without an
        Export Layer Stack node) names its layers ``<node>_<port>`` either way.

    Returns
    -------
    BatchResult

    Raises
    ------
    InputError
        Unknown format, an output file would be one of the input photos
        (nothing is written then), or the folder cannot be created or is in
        use by another run (``FolderLockedError``).
    GraphError
        The graph has no input node or no result.
    """
    from renderer.image_io import write_image

    if fmt not in OUTPUT_FORMATS:
        raise InputError(f"--format {fmt!r}: choose one of {', '.join(OUTPUT_FORMATS)}")
    input_id = find_input_node(graph, input_node)
    result_port = find_result(graph)
    exporters = sorted(i for i, n in graph.nodes.items() if n.type == "export_stack")
    output_dir = output_dir.resolve()   # node paths resolve against the graph's folder, not the cwd
    plan = _plan_outputs(photos, output_dir, fmt, layers, exporters)
    _refuse_overwriting_inputs(photos, plan)
    from renderer.folder_lock import folder_lock
    if executor is not None and executor.shard is not None:
        keep = set(executor.shard.select(range(len(photos))))
        photos = [p for k, p in enumerate(photos) if k in keep]
        plan = [x for k, x in enumerate(plan) if k in keep]
    precision = check_layer_precision(layer_precision)
    check_layer_names(layer_names)
    with folder_lock(output_dir, "neucomp run"), \
            exporter_params(graph, exporters, precision=layer_precision, layer_names=layer_names):
        remove_stale_temporaries(output_dir)
        if executor is not None and executor.kind == "ray":
            try:
                return _replay_on_ray(graph, photos, plan, input_id, result_port, exporters, layers, executor,
                                      progress, precision)
            finally:
                remove_stale_temporaries(output_dir)     # what killed workers left
        return _replay_photos(graph, photos, plan, input_id, result_port, exporters, layers,
                              progress, evaluator or Evaluator(graph), write_image, precision)


_TASK_STATE: dict = {}


def replay_task(shared: dict, key: tuple) -> tuple[list[str] | None, str | None]:
    """One photo of a batch on a Ray worker: (written files, None) or (None, failure message).

    ``shared``: the graph document and what :func:`replay` planned; ``key``:
    (index, photo, composite path, {exporter: stack path}).  The worker keeps
    one graph and evaluator per batch, so what does not depend on the photo
    (object loading, PRT) runs once per worker.
    """
    from renderer.image_io import write_image

    from .graph_file import graph_from_dict
    ident = id(shared)
    state = _TASK_STATE.get("batch")
    if state is None or state[0] != ident:
        graph = graph_from_dict(shared["graph"], base_dir=shared["base_dir"])
        state = (ident, graph, Evaluator(graph))
        _TASK_STATE["batch"] = state
    _, graph, evaluator = state
    _, photo, out_path, stacks = key
    one = _replay_photos(graph, [Path(photo)], [(Path(out_path), {k: Path(v) for k, v in stacks.items()})],
                         shared["input_id"], shared["result_port"], shared["exporters"], shared["layers"],
                         None, evaluator, write_image, shared.get("precision", "auto"))
    if one.failures:
        return None, one.failures[0][1]
    return one.written[str(Path(photo))], None


def _replay_on_ray(graph, photos, plan, input_id, result_port, exporters, layers, spec, progress,
                   precision="auto") -> BatchResult:
    """:func:`replay`'s loop as Ray tasks, one per photo; the result in the photos' order."""
    from datagen.executor import RayTasks

    from .graph_file import graph_to_dict
    shared = {"graph": graph_to_dict(graph), "base_dir": graph.base_dir, "input_id": input_id,
              "result_port": tuple(result_port), "exporters": list(exporters), "layers": bool(layers),
              "precision": precision}
    keys = [(k, str(photo), str(out_path), {ex: str(p) for ex, p in stacks.items()})
            for k, (photo, (out_path, stacks)) in enumerate(zip(photos, plan))]
    outcome: dict[int, tuple] = {}
    bar = progress(range(len(keys))) if progress else None
    ticks = iter(bar) if bar is not None else None
    with RayTasks(spec, replay_task, shared) as tasks:
        for item in tasks.run(keys):
            if item is None:
                continue
            outcome[item.key[0]] = item.value
            if ticks is not None:
                next(ticks, None)
    if ticks is not None:
        for _ in ticks:
            pass
    result = BatchResult()
    for k, photo in enumerate(photos):
        written, failure = outcome[k]
        if failure is None:
            result.written[str(photo)] = written
        else:
            result.failures.append((str(photo), failure))
    return result


def _replay_photos(graph, photos, plan, input_id, result_port, exporters, layers, progress, evaluator,
                   write_image, precision="auto") -> BatchResult:
    """The loop of :func:`replay`: every photo, each failure caught and recorded."""
    result = BatchResult()
    iterator = progress(photos) if progress else photos
    for photo, (out_path, stacks) in zip(iterator, plan):
        try:
            if not photo.exists():
                raise InputError(f"{photo}: no such file")
            graph.set_param(input_id, "path", str(photo.resolve()))
            written: list[str] = []
            if layers and exporters:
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
                stack_path = stacks[""]
                _write_default_stack(evaluator, image, stack_path, precision)
                written.append(str(stack_path))
            result.written[str(photo)] = written
        except NeucompError as exc:
            result.failures.append((str(photo), str(exc)))
        except MemoryError:
            # Drop what this photo left in memory so the next one has a chance.
            values = image = None
            evaluator.last_values.clear()
            evaluator.cache.clear()
            result.failures.append((str(photo), "out of memory while processing this photo (MemoryError); "
                                                 "try a smaller photo, or set the load_image node's "
                                                 "max_megapixels lower or downscale=true"))
        except Exception as exc:  # a bug somewhere: this photo fails, the batch goes on
            result.failures.append((str(photo), f"unexpected error ({type(exc).__name__}: {exc})"))
    return result


def _plan_outputs(photos: list[Path], output_dir: Path, fmt: str, layers: bool,
                  exporters: list[str]) -> list[tuple[Path, dict[str, Path]]]:
    """Per photo, the composite path and the stack paths (by exporter id; ``""``
    for the default stack), in the order of ``photos``."""
    used: set[str] = set()
    plan = []
    for photo in photos:
        stem = _unique_stem(photo, used)
        stacks: dict[str, Path] = {}
        if layers and exporters:
            stacks = {ex: output_dir / (f"{stem}.exr" if len(exporters) == 1 else f"{stem}_{ex}.exr")
                      for ex in exporters}
        elif layers:
            stacks = {"": output_dir / f"{stem}.exr"}
        plan.append((output_dir / f"{stem}.{fmt}", stacks))
    return plan


def _refuse_overwriting_inputs(photos: list[Path], plan: list[tuple[Path, dict[str, Path]]]) -> None:
    """InputError when an output path is one of the input photos (both resolved)."""
    inputs = {}
    for photo in photos:
        try:
            inputs[Path(os.path.expanduser(photo)).resolve()] = photo
        except (OSError, RuntimeError):
            continue
    for out_path, stacks in plan:
        for target in (out_path, *stacks.values()):
            resolved = target.resolve()
            if resolved in inputs:
                raise InputError(f"--output: the result {target} would overwrite the input photo "
                                 f"{inputs[resolved]}; choose another output folder or --format")


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Remove temporary files an interrupted batch left in ``folder``.

    Uses :func:`renderer.atomic.remove_stale_temporaries` where it exists
    (it leaves the temporaries of writes still in flight alone); otherwise
    removes the regular files named as :func:`renderer.atomic.atomic_path`
    names the temporaries of the files a batch writes
    (``.<name>.<ext>.tmp-XXXXXXXX.<ext>`` or ``.<name>.<ext>.XXXXXXXX.<ext>``
    for ``ext`` in png, jpg, tif, exr).  Nothing else is touched.

    Parameters
    ----------
    folder : Path
        The output folder (a missing folder has nothing to remove).

    Returns
    -------
    list of Path
        The files removed.
    """
    try:
        from renderer.atomic import remove_stale_temporaries as atomic_cleanup
    except ImportError:
        atomic_cleanup = None
    if atomic_cleanup is not None:
        try:
            return list(atomic_cleanup(folder))
        except OSError:
            return []
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not _TEMPORARY.fullmatch(entry.name):
            continue
        try:
            if not stat.S_ISREG(entry.stat(follow_symlinks=False).st_mode):
                continue
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _write_default_stack(evaluator: Evaluator, composite: np.ndarray, path: Path, precision: str = "auto") -> None:
    """A stack of every image-like output evaluated for this photo, named
    ``<node>_<port>``, with the composite as the default layer, its layers
    stored as ``precision`` says (:func:`renderer.layer_stack.write_layer_stack`)."""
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
                      default_layer="composite", precision=precision)
