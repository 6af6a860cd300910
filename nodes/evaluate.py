"""Pull evaluation of a graph with a content-keyed cache.

Every node output is cached under a key built from the node's type, version,
parameters, bypass state and the keys of its inputs, plus a content
fingerprint of the files it reads (ComfyUI's signature idea).  Changing a
parameter changes the key of that node and of everything downstream, so only
those re-run; an overridden port's key is the override's own.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np

from renderer.errors import NeucompError

from .branches import BranchRunner, machine_threads
from .errors import NodeError, PortValueError
from .events import GraphEvent
from .fingerprint import canonical_json, digest, file_fingerprint
from .graph import Graph, Override
from .graph_file import graph_to_dict
from .overrides import load_override
from .paths import resolve_path
from .schema import ExecContext
from .types import check_value


#: Per node type, ``check(connected input names) -> {input: why}``: the optional
#: inputs a node needs once some others are connected (the blend's colour and
#: alpha come as a pair, C∘A).  Node modules fill it (compositing_nodes).
INPUT_CHECKS: dict[str, Callable[[set[str]], dict[str, str]]] = {}


def missing_inputs(graph: Graph, node_id: str, links: dict[str, tuple[str, str]] | None = None) -> dict[str, str]:
    """The inputs ``node_id`` needs that are not connected: ``{port: why}``.

    A required input (``Port(optional=False)``) the node reads, and an optional
    one its type's :data:`INPUT_CHECKS` asks for given what is connected.  A
    bypassed node needs only what its bypass passes through.  The evaluator
    refuses a missing required input (:meth:`Evaluator.read_links`) and notes
    the others on the node's run; the node editor shows them as a badge.
    ``links``: the node's ``Graph.inputs_of``, if known already.
    """
    node = graph.node(node_id)
    schema = node.schema
    links = graph.inputs_of(node_id) if links is None else links
    passed = set(schema.bypass.values()) if node.bypass else None
    out: dict[str, str] = {}
    for port in schema.inputs:
        skipped = (port.name not in passed) if passed is not None else port.bypass_only
        if not skipped and not port.optional and port.name not in links:
            out[port.name] = "is not connected (the node needs it)"
    check = INPUT_CHECKS.get(schema.type_id)
    if check is not None and not node.bypass:
        for port, why in check(set(links)).items():
            if port not in links:
                out.setdefault(port, why)
    return out


def input_notes(graph: Graph, node_id: str, links: dict[str, tuple[str, str]] | None = None) -> list[str]:
    """The evaluator's notes on a node about inputs it needs but that are not
    connected (the optional ones of :data:`INPUT_CHECKS`; a missing required
    input is an error, not a note)."""
    schema = graph.node(node_id).schema
    return [f"input '{port}' {why}" for port, why in missing_inputs(graph, node_id, links).items()
            if schema.input(port) is not None and schema.input(port).optional]


@dataclass
class NodeRun:
    """How one node fared in one evaluation."""

    time_ms: float = 0.0
    cached: bool = False
    error: str | None = None
    notes: list[str] = field(default_factory=list)


@dataclass
class EvalReport:
    """Per-node timings and cache hits of one :meth:`Evaluator.evaluate` call."""

    runs: dict[str, NodeRun] = field(default_factory=dict)
    total_ms: float = 0.0

    def executed(self) -> list[str]:
        """Nodes that really ran (not served from the cache), in run order."""
        return [n for n, r in self.runs.items() if not r.cached and r.error is None]

    def summary(self) -> str:
        parts = [f"{n} {'cache' if r.cached else f'{r.time_ms:.1f} ms'}" for n, r in self.runs.items()]
        return f"{self.total_ms:.1f} ms total: " + ", ".join(parts)


def _nbytes(outputs: dict[str, Any]) -> int:
    total = 0
    for v in outputs.values():
        if isinstance(v, np.ndarray):
            total += v.nbytes
        elif isinstance(v, dict):
            total += sum(a.nbytes for a in v.values() if isinstance(a, np.ndarray))
    return total


class OutputCache:
    """LRU cache of node outputs, bounded in bytes; safe to share between
    threads (the app's GUI thread may clear it while its worker evaluates)."""

    def __init__(self, max_bytes: int = 2 << 30) -> None:
        self._lock = threading.Lock()
        self.max_bytes = max_bytes
        self._entries: OrderedDict[str, tuple[dict[str, Any], int]] = OrderedDict()
        self._bytes = 0
        #: milliseconds of each node's last run, by (node id, type, bypass state):
        #: evaluators sharing this cache share it (the branch scheduling reads it)
        self.run_ms: dict[tuple, float] = {}

    def get(self, key: str) -> dict[str, Any] | None:
        with self._lock:
            entry = self._entries.get(key)
            if entry is None:
                return None
            self._entries.move_to_end(key)
            return entry[0]

    def put(self, key: str, outputs: dict[str, Any]) -> None:
        size = _nbytes(outputs)
        with self._lock:
            if key in self._entries:
                self._bytes -= self._entries.pop(key)[1]
            self._entries[key] = (outputs, size)
            self._bytes += size
            while self._bytes > self.max_bytes and len(self._entries) > 1:
                _, (_, s) = self._entries.popitem(last=False)
                self._bytes -= s

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
            self._bytes = 0

    def __len__(self) -> int:
        return len(self._entries)


class Evaluator:
    """Evaluates a :class:`Graph` on demand, caching every node's outputs.

    One evaluator belongs to one graph; it is safe to call from one worker
    thread at a time (a lock serialises calls).  Within a call, independent
    branches may run on helper threads (:mod:`nodes.branches`); events and
    report entries of those nodes come from the thread that ran them.
    """

    def __init__(self, graph: Graph, cache: OutputCache | None = None, proxy: int = 1,
                 threads: int | None = None, parallel: bool = True) -> None:
        """``proxy``: evaluate at 1/proxy of the sources' resolution (Nuke's proxy
        mode): the :attr:`NodeSchema.proxy_outputs` of every source node are
        area-averaged by that factor (:func:`proxy_picture`) and cached under
        their own keys; 1 (the default) is full resolution.

        ``threads``: CPU threads the evaluation may use (default: those of this
        process); ``parallel``: run independent branches side by side, each with
        its share of them (:mod:`nodes.branches`); False runs every node in turn."""
        if isinstance(proxy, bool) or not isinstance(proxy, int) or not 1 <= proxy <= 8:
            raise ValueError(f"proxy scale must be an integer 1..8, got {proxy!r}")
        self.graph = graph
        self.proxy = proxy
        self.cache = cache if cache is not None else OutputCache()
        self.last_report = EvalReport()
        self.last_values: dict[str, dict[str, Any]] = {}
        self._lock = threading.RLock()
        self._branches = BranchRunner(self, machine_threads() if threads is None else threads, parallel)
        self._pulled: dict[str, set[str]] | None = None     # this evaluation's pulled ports (see evaluate)
        self._links_in: dict[str, dict[str, tuple[str, str]]] | None = None  # this evaluation's (see _inputs_of)

    # ----- keys ------------------------------------------------------------------
    def node_key(self, node_id: str, _memo: dict[str, str] | None = None) -> str:
        """The cache key of a node's outputs."""
        memo = {} if _memo is None else _memo
        if node_id in memo:
            return memo[node_id]
        node = self.graph.node(node_id)
        schema = node.schema
        inputs = {port: self.port_key(src, sport, memo) for port, (src, sport) in self._inputs_of(node_id).items()}
        files = {name: file_fingerprint(resolve_path(node.params[name], self.graph.base_dir))
                 for name in schema.file_params if node.params.get(name)}
        key = digest(schema.type_id, str(schema.version), canonical_json(node.params), str(node.bypass),
                     canonical_json(inputs), canonical_json(files))
        if self._proxied(schema, node):
            key = digest(key, "proxy", str(self.proxy))
        memo[node_id] = key
        return key

    def _inputs_of(self, node_id: str) -> dict[str, tuple[str, str]]:
        """``Graph.inputs_of``; during an evaluation from an index of the links made at its
        start (a frame asks for each node's a few times, and each ask scanned every link;
        the graph does not change during an evaluation).  Callers do not write the dict."""
        index = self._links_in
        if index is None:
            return self.graph.inputs_of(node_id)
        return index.get(node_id, _NO_LINKS)

    def _proxied(self, schema, node) -> bool:
        return self.proxy > 1 and bool(schema.proxy_outputs) and not node.bypass

    def port_key(self, node_id: str, port: str, _memo: dict[str, str] | None = None) -> str:
        """The key of one output port (the override's own key when overridden)."""
        ov = self.graph.node(node_id).overrides.get(port)
        if ov is not None:
            return self._override_key(ov)
        return self.node_key(node_id, _memo) + ":" + port

    def _override_key(self, ov: Override) -> str:
        if ov.kind == "file":
            path = resolve_path(ov.path, self.graph.base_dir)
            return digest("override-file", path, file_fingerprint(path))
        return digest("override-constant", canonical_json(ov.value))

    # ----- evaluation ------------------------------------------------------------
    def evaluate(self, targets: Iterable[tuple[str, str] | str]) -> dict:
        """Evaluate output ports.

        Parameters
        ----------
        targets : iterable of ``(node_id, port)`` or ``node_id``
            A bare node id evaluates all that node's outputs (for sinks,
            running them is the point).

        Returns
        -------
        dict mapping each target to its value (a port) or its outputs dict (a node).

        Raises
        ------
        NodeError
            From the first node that fails; nodes evaluated before it keep
            their cache entries, and ``last_report`` records the failure.
        """
        with self._lock:
            report = EvalReport()
            self.last_report = report
            self._branches.reset()
            memo: dict[str, str] = {}
            t0 = time.perf_counter()
            try:
                targets = list(targets)
                self._links_in = links_by_node(self.graph)
                self._pulled = pulled_ports(self.graph, targets, self._links_in)
                self._branches.prefetch(targets, report, memo)
                out: dict = {}
                for t in targets:
                    if isinstance(t, str):
                        out[t] = self._outputs(t, report, memo)
                    else:
                        out[t] = self._port_value(t[0], t[1], report, memo)
                return out
            finally:
                self._links_in = None
                report.total_ms = (time.perf_counter() - t0) * 1000.0

    def value(self, node_id: str, port: str) -> Any:
        """Evaluate one output port and return its value."""
        return self.evaluate([(node_id, port)])[(node_id, port)]

    def _port_value(self, node_id: str, port: str, report: EvalReport, memo: dict[str, str]) -> Any:
        node = self.graph.node(node_id)
        schema = node.schema
        out_port = schema.output(port)
        if out_port is None:
            raise NodeError(node_id, node.type, f"has no output '{port}'")
        ov = node.overrides.get(port)
        if ov is not None:
            key = self._override_key(ov)
            cached = self.cache.get(key)
            if cached is None:
                try:
                    cached = {port: load_override(ov, out_port.type, self.graph.base_dir)}
                except NeucompError as exc:
                    raise NodeError(node_id, node.type, f"override of output '{port}': {exc}") from exc
                self.cache.put(key, cached)
            report.runs.setdefault(node_id, NodeRun(cached=True, notes=[f"output '{port}' overridden"]))
            return cached[port]
        outputs = self._outputs(node_id, report, memo)
        if port not in outputs:
            why = "is bypassed and its bypass does not pass this output" if node.bypass else "did not produce it"
            raise NodeError(node_id, node.type, f"output '{port}' is not available: the node {why}")
        return outputs[port]

    def _outputs(self, node_id: str, report: EvalReport, memo: dict[str, str]) -> dict[str, Any]:
        node = self.graph.node(node_id)
        schema = node.schema
        key = self.node_key(node_id, memo)
        hit = self.cache.get(key) if schema.cacheable else None
        if hit is not None and not self._has_pulled(schema, node_id, hit):
            hit = None                   # a run that left out a lazy output this evaluation pulls
        if hit is not None:
            report.runs.setdefault(node_id, NodeRun(cached=True, notes=input_notes(self.graph, node_id,
                                                                                   self._inputs_of(node_id))))
            self.last_values[node_id] = hit
            return hit
        flight, owner = self._branches.flights.claim(node_id)
        if not owner:                    # another branch is computing it: wait for its outputs
            return flight.result()
        try:
            if self._proxied(schema, node):
                outputs = self._proxy_outputs(node_id, key, report, memo)
            else:
                outputs = self._run_node(node_id, key, report, memo)
        except BaseException as exc:
            flight.fail(exc)
            raise
        flight.finish(outputs)
        return outputs

    def _run_node(self, node_id: str, key: str, report: EvalReport, memo: dict[str, str]) -> dict[str, Any]:
        node = self.graph.node(node_id)
        schema = node.schema
        if schema.thread_bound and self._branches.on_pool_thread():
            raise NodeError(node_id, node.type, "must run on the thread that evaluates the graph, not on a "
                                                "branch thread (evaluate it with parallel=False)")
        links = self.read_links(node_id)
        values = self._branches.input_values(node_id, links, report, memo)
        inputs = {port.name: values.get(port.name) for port in schema.inputs}
        ctx = ExecContext(node_id=node_id, base_dir=self.graph.base_dir or "",
                          graph_document=lambda: graph_to_dict(self.graph), threads=self._branches.threads(),
                          wanted=self._wanted(schema, node_id),
                          input_keys={port: self.port_key(src, sport, memo) for port, (src, sport) in links.items()})
        t0 = time.perf_counter()
        try:
            if node.bypass:
                outputs = {out: inputs.get(inp) for out, inp in schema.bypass.items() if inputs.get(inp) is not None}
            else:
                outputs = schema.execute(ctx, inputs, dict(node.params))
            self._check_outputs(node_id, outputs)
        except NodeError as exc:
            self._fail(node_id, report, exc)
            raise
        except PortValueError as exc:
            err = NodeError(node_id, node.type, str(exc), port=exc.port)
            self._fail(node_id, report, err)
            raise err from exc
        except NeucompError as exc:
            err = NodeError(node_id, node.type, str(exc))
            self._fail(node_id, report, err)
            raise err from exc
        except MemoryError as exc:
            err = NodeError(node_id, node.type, "ran out of memory")
            self._fail(node_id, report, err)
            raise err from exc
        except Exception as exc:  # a bug in a node: still one message, the cause kept
            err = NodeError(node_id, node.type, f"internal error: {type(exc).__name__}: {exc}")
            self._fail(node_id, report, err)
            raise err from exc
        ms = (time.perf_counter() - t0) * 1000.0
        report.runs[node_id] = NodeRun(time_ms=ms, cached=False,
                                       notes=list(ctx.notes) + input_notes(self.graph, node_id, self._inputs_of(node_id)))
        self.cache.run_ms[self._run_key(node_id)] = ms
        if schema.cacheable:
            self.cache.put(key, outputs)
        self.last_values[node_id] = outputs
        self.graph.events.emit(GraphEvent("output_changed", node_id, {"time_ms": ms}))
        return outputs

    def _run_key(self, node_id: str) -> tuple:
        node = self.graph.node(node_id)
        return node_id, node.schema.type_id, node.bypass

    def recent_run_ms(self, node_id: str) -> float | None:
        """Milliseconds of the last run of this node (same id, type and bypass
        state) with this cache, in any evaluation; None if it has not run."""
        return self.cache.run_ms.get(self._run_key(node_id))

    def read_links(self, node_id: str) -> dict[str, tuple[str, str]]:
        """The links into ``node_id`` that its evaluation reads: input port →
        (source node, source port).  A bypassed node reads only what its bypass
        passes; a running one skips its ``bypass_only`` inputs.

        Raises
        ------
        NodeError
            A required input that is read is not connected.
        """
        node = self.graph.node(node_id)
        schema = node.schema
        links = self._inputs_of(node_id)
        passed = set(schema.bypass.values()) if node.bypass else None
        read: dict[str, tuple[str, str]] = {}
        for port in schema.inputs:
            if (port.name not in passed) if passed is not None else port.bypass_only:
                continue
            if port.name in links:
                read[port.name] = links[port.name]
            elif not port.optional:
                raise NodeError(node_id, node.type, "is not connected", port=port.name)
        return read

    def _proxy_outputs(self, node_id: str, key: str, report: EvalReport, memo: dict[str, str]) -> dict[str, Any]:
        """A source node's outputs at the proxy scale, from its full-resolution ones."""
        schema = self.graph.node(node_id).schema
        full_eval = Evaluator(self.graph, self.cache, threads=self._branches.threads(),
                              parallel=self._branches.parallel)
        full = full_eval._outputs(node_id, report, {})
        t0 = time.perf_counter()
        outputs = {name: proxy_picture(value, self.proxy) if name in schema.proxy_outputs else value
                   for name, value in full.items()}
        run = report.runs.get(node_id) or NodeRun()
        report.runs[node_id] = NodeRun(time_ms=run.time_ms + (time.perf_counter() - t0) * 1000.0,
                                       cached=False, notes=run.notes + [f"proxy 1/{self.proxy}"])
        self.cache.put(key, outputs)
        self.last_values[node_id] = outputs
        return outputs

    def _wanted(self, schema, node_id: str) -> frozenset[str] | None:
        """The lazy outputs of ``node_id`` this evaluation pulls (None: all, as outside evaluate)."""
        if self._pulled is None or not any(p.lazy for p in schema.outputs):
            return None
        pulled = self._pulled.get(node_id)
        return None if pulled is None else frozenset(p.name for p in schema.outputs if p.lazy and p.name in pulled)

    def _has_pulled(self, schema, node_id: str, outputs: dict) -> bool:
        """Whether cached ``outputs`` hold every lazy output this evaluation pulls."""
        wanted = self._wanted(schema, node_id)
        lazy = (p.name for p in schema.outputs if p.lazy)
        return all(name in outputs for name in (lazy if wanted is None else wanted))

    def _check_outputs(self, node_id: str, outputs: dict[str, Any]) -> None:
        node = self.graph.node(node_id)
        for name, value in outputs.items():
            port = node.schema.output(name)
            if port is None:
                raise NodeError(node_id, node.type, f"produced an undeclared output '{name}'")
            problem = check_value(port.type, value)
            if problem:
                raise NodeError(node_id, node.type, f"output '{name}': {problem}")

    def _fail(self, node_id: str, report: EvalReport, err: NodeError) -> None:
        report.runs[node_id] = NodeRun(error=err.reason)
        self.graph.events.emit(GraphEvent("node_failed", node_id, {"error": str(err)}))


_NO_LINKS: dict[str, tuple[str, str]] = {}


def links_by_node(graph) -> dict[str, dict[str, tuple[str, str]]]:
    """Every node's ``Graph.inputs_of`` at once: ``{node id: {input port: (src id, src port)}}``."""
    out: dict[str, dict[str, tuple[str, str]]] = {}
    for (dst, port), src in graph.links.items():
        out.setdefault(dst, {})[port] = src
    return out


def pulled_ports(graph, targets, links: dict | None = None) -> dict[str, set[str]]:
    """Which output ports of which nodes an evaluation of ``targets`` may read: the targets
    (a bare node id: all its outputs) and, upstream, every output linked into an input of a
    node it reaches (a bypassed node's bypass inputs only; every other input, the node's
    ``bypass_only`` ones aside).  Used for the lazy outputs (:class:`nodes.schema.Port`).
    ``links``: :func:`links_by_node` of the graph, if made already."""
    pulled: dict[str, set[str]] = {}
    todo: list[str] = []
    for t in targets:
        node_id, port = (t, None) if isinstance(t, str) else t
        if node_id not in graph.nodes:
            continue
        ports = {p.name for p in graph.nodes[node_id].schema.outputs} if port is None else {port}
        pulled.setdefault(node_id, set()).update(ports)
        todo.append(node_id)
    seen: set[str] = set()
    while todo:
        node_id = todo.pop()
        if node_id in seen:
            continue
        seen.add(node_id)
        node = graph.nodes[node_id]
        inputs = graph.inputs_of(node_id) if links is None else links.get(node_id, {})
        if node.bypass:
            names = set(node.schema.bypass.values())
        else:
            names = {p.name for p in node.schema.inputs if not p.bypass_only}
        for name, (src, sport) in inputs.items():
            if name in names and src in graph.nodes:
                pulled.setdefault(src, set()).add(sport)
                todo.append(src)
    return pulled


def evaluate_targets(graph: Graph, cache: OutputCache | None, targets: list, proxy: int = 1,
                     evaluators: list | None = None) -> tuple[dict, "Evaluator", int]:
    """Evaluate ``targets`` of ``graph`` at 1/``proxy`` of the sources' resolution, and at full
    resolution when the graph cannot run at the proxy size (a layer of a fixed size).

    Returns ``(values, the evaluator that made them, the proxy scale used)``; raises what
    :meth:`Evaluator.evaluate` raises.  ``evaluators``: a list each evaluator made is
    appended to, so that a caller whose evaluation raised still has the last one's
    :attr:`Evaluator.last_report`.  The app's worker and the engine process
    (:mod:`nodes.engine_process`) both evaluate through it."""
    made = evaluators if evaluators is not None else []
    made.append(Evaluator(graph, cache=cache, proxy=proxy))
    try:
        return made[-1].evaluate(targets), made[-1], proxy
    except NeucompError:
        if proxy == 1:
            raise
    made.append(Evaluator(graph, cache=cache))
    return made[-1].evaluate(targets), made[-1], 1


def proxy_picture(value: Any, scale: int) -> Any:
    """An (H, W, C) float picture area-averaged to ``(ceil(H / scale), ceil(W / scale), C)``.

    ``cv2.INTER_AREA`` (the mean of each ``scale x scale`` block; blocks cut by
    the border average what they hold, as the image is edge-padded first).
    Other values are returned unchanged.
    """
    import cv2
    if scale == 1 or not isinstance(value, np.ndarray) or value.ndim != 3 or value.shape[:2] == (1, 1):
        return value
    h, w, c = value.shape
    ph, pw = -(-h // scale) * scale, -(-w // scale) * scale
    a = np.ascontiguousarray(value, np.float32)
    if (ph, pw) != (h, w):
        a = np.pad(a, ((0, ph - h), (0, pw - w), (0, 0)), mode="edge")
    out = cv2.resize(a, (pw // scale, ph // scale), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(out.reshape(ph // scale, pw // scale, c), dtype=np.float32)
