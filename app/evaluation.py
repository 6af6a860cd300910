"""Graph evaluation off the GUI thread.

One persistent worker thread per process (:func:`shared_worker`, a
``QThread`` with a worker ``QObject``) runs every evaluation.  It has to be
the same thread every time: the renderer's EGL/OpenGL context is bound to the
thread that creates it (``renderer.gl_float.shared_context``), so a pool, or
a second thread, would fail on its first render.

The GUI side (:class:`EvalService`, one per window) snapshots the graph on
the GUI thread (``graph.copy()``) when it asks for an evaluation, so the
worker never reads the live graph that the user keeps editing.  Requests are
coalesced: the worker keeps only the newest pending request per window, so
while the user drags, the newest position always wins and no backlog builds
up.  Each request evaluates a fresh :class:`~nodes.evaluate.Evaluator`
pointed at that copy with the worker's one shared
:class:`~nodes.evaluate.OutputCache` (keys are content hashes, so they are
valid across copies): unchanged nodes are cache hits.

A drag's proxy frames go to the engine's own process
(:class:`nodes.engine_process.EngineProcess`) once it is up: there they do
not share the GIL with the GUI thread (a 4K photo's proxy frames 48 -> 40 ms,
19.8 -> 23.2 fps, ``bench gui``).  Full-resolution drag frames stay here:
their arrays cost more to copy across than the GIL costs them on two cores
(1080p 18 fps either way; 4K 8.6 -> 5.5 fps).  The worker starts the process
at the first drag of :data:`ENGINE_AFTER_FRAMES` proxy frames or more,
primes its cache after every full evaluation from then on, and evaluates a frame itself whenever the process
is not ready, busy priming, or answers with an error.  The full-resolution
frame after such a drag is made here while the cache still holds the frame
before it, so it needs a second set of frame buffers: at the drag's first frame
from the process the worker has them made ahead
(:meth:`renderer.frame_buffers.FrameBuffers.reserve`, with the counts of its
last full-resolution frame).
"""
from __future__ import annotations

import atexit
import itertools
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import QCoreApplication, QObject, QThread, QTimer, Qt, Signal, Slot

from nodes.engine_process import EngineProcess, enabled as engine_process_enabled
from nodes.errors import NodeError
from nodes.evaluate import EvalReport, Evaluator, NodeRun, evaluate_targets
from nodes.frame_cache import FrameCache
from nodes.graph import Graph
from nodes.types import PortType
from renderer.errors import NeucompError
from renderer.frame_buffers import FRAMES

from .display import thumbnail_for
from .settings import logger

#: port types whose values the layer inspector shows
PICTURE_TYPES = (PortType.IMAGE, PortType.MASK, PortType.FEATURES, PortType.STACK, PortType.SH, PortType.SH_RGB,
                 PortType.LAYERS)
CACHE_BYTES = 3 << 30
#: proxy frames of one drag after which the engine process is started (about half a second)
ENGINE_AFTER_FRAMES = 12


@dataclass
class EvalRequest:
    """What a window asks the worker to evaluate."""

    owner: int
    generation: int
    graph: Graph
    primary: tuple[str, str] | None
    full: bool = True            # also every other output (thumbnails)
    thumb_size: int = 112
    transient: bool = False      # a drag frame: new outputs go to the cache's frame tier
    proxy: int = 1               # evaluate at 1/proxy of the photo's resolution (a drag's proxy frames)
    drag_proxy: int = 1          # a full request: the next drag's proxy scale (the engine process is primed at it)
    drag: bool = False           # a frame of a drag (the engine process evaluates it when it can)


@dataclass
class EvalResult:
    """What came back.  ``report`` is the primary evaluation's
    (``Evaluator.last_report``: per-node ms and cache hits); ``runs`` merges
    every evaluation of this request (first one wins per node)."""

    owner: int
    generation: int
    primary: tuple[str, str] | None
    value: Any = None
    error: str | None = None
    failed: dict[str, str] = field(default_factory=dict)        # node id → reason
    report: EvalReport = field(default_factory=EvalReport)
    runs: dict[str, NodeRun] = field(default_factory=dict)
    values: dict[tuple[str, str], Any] = field(default_factory=dict)
    thumbnails: dict[tuple[str, str], np.ndarray | None] = field(default_factory=dict)
    full: bool = False
    complete: bool = True       # False when a newer request cut the full pass short
    wall_ms: float = 0.0
    proxy: int = 1              # the scale the values were evaluated at (1: full resolution)
    #: the primary of a full request, sent ahead of the rest of its pass (thumbnails, every other
    #: output) so that the frame is on screen as soon as it is made; the whole result follows
    partial: bool = False
    #: the copy of the graph that was evaluated (its parameters gave these values)
    graph: Graph | None = None
    #: evaluated in the engine's own process (:mod:`nodes.engine_process`)
    remote: bool = False


@dataclass
class EvalTask:
    """A one-off evaluation (an export): not coalesced; answered by the
    worker's ``task_done(token, values or None, error or None)``."""

    owner: int
    graph: Graph
    targets: list
    token: int = 0


class EvalWorker(QObject):
    """Lives on the evaluation thread.  ``submit`` and ``submit_task`` may be
    called from any thread; the work runs on the worker's thread."""

    finished = Signal(object)        # EvalResult
    task_done = Signal(int, object, object)   # token, values, error
    _wake = Signal()
    _warm = Signal()

    def __init__(self) -> None:
        super().__init__()
        self.cache = FrameCache(CACHE_BYTES)
        self._lock = threading.Lock()
        self._pending: dict[int, EvalRequest] = {}
        self._tasks: deque[EvalTask] = deque()
        self._scheduled = False
        self.thread_ident: int | None = None
        self.evaluations = 0
        self._wake.connect(self._process, Qt.ConnectionType.QueuedConnection)
        self._warm.connect(self._warm_up, Qt.ConnectionType.QueuedConnection)
        self._warmed = False
        self._engine_lock = threading.Lock()
        self.engine: EngineProcess | None = None
        self._drag_frames = 0          # proxy frames of the drag in progress, before the engine process
        #: the frame buffers the last full-resolution frame here took (renderer.frame_buffers), and
        #: whether the drag in the engine process has had them made ahead for the frame after it
        self._full_frame_buffers: dict = {}
        self._buffers_reserved = True

    def warm_up(self) -> None:
        """Import what the viewer's first click needs on the worker's thread, once (from any
        thread): open3d, for picking, takes 1.4 s to import here, which the GUI thread would
        otherwise spend frozen on the user's first click on the photo."""
        if not self._warmed:
            self._warmed = True
            self._warm.emit()

    @Slot()
    def _warm_up(self) -> None:
        try:
            import open3d  # noqa: F401
        except Exception:  # noqa: BLE001 - picking reports its own error when it is used
            logger().exception("warming up open3d")

    def prepare_engine(self, graph: Graph, primary: tuple[str, str], proxy: int) -> None:
        """Start the engine process if it is not running (and may be used) and prime it with
        ``primary`` of ``graph`` (a copy) at the proxy scale ``proxy`` (any thread)."""
        with self._engine_lock:
            if self.engine is None and engine_process_enabled():
                self.engine = EngineProcess()
                self.engine.start()
            if self.engine is not None:
                self.engine.prime(graph, [primary], proxy)

    def wait_engine(self, timeout_s: float = 60.0) -> bool:
        """Wait (any thread) until the engine process is up and primed; False when it is not
        used (off, not started, or given up) or not ready in ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._engine_lock:
                if self.engine is None:
                    return False
                if self.engine.ready() or not self.engine.alive:
                    return self.engine.alive
            time.sleep(0.02)
        return False

    def close_engine(self) -> None:
        with self._engine_lock:
            if self.engine is not None:
                self.engine.close()

    def submit(self, request: EvalRequest) -> None:
        """Queue ``request``, replacing any older pending one of its owner."""
        with self._lock:
            self._pending[request.owner] = request
            self._schedule()

    def submit_task(self, task: EvalTask) -> None:
        with self._lock:
            self._tasks.append(task)
            self._schedule()

    def has_pending(self, owner: int) -> bool:
        with self._lock:
            return owner in self._pending

    def _schedule(self) -> None:
        if not self._scheduled:
            self._scheduled = True
            self._wake.emit()

    @Slot()
    def _process(self) -> None:
        self.thread_ident = threading.get_ident()
        while True:
            with self._lock:
                if self._tasks:
                    job: EvalTask | EvalRequest = self._tasks.popleft()
                elif self._pending:
                    owner = next(iter(self._pending))
                    job = self._pending.pop(owner)
                else:
                    self._scheduled = False
                    return
            try:
                if isinstance(job, EvalTask):
                    self._run_task(job)
                else:
                    self.finished.emit(self._evaluate(job))
            except Exception as exc:  # noqa: BLE001 - never let a failure kill the worker
                logger().exception("evaluation worker")
                if isinstance(job, EvalRequest):
                    self.finished.emit(EvalResult(job.owner, job.generation, job.primary,
                                                  error=f"internal error: {type(exc).__name__}: {exc}"))

    def _run_task(self, task: EvalTask) -> None:
        self.cache.begin(transient=False)
        ev = Evaluator(task.graph, cache=self.cache)
        try:
            values = ev.evaluate(task.targets)
        except NeucompError as exc:
            self.task_done.emit(task.token, None, str(exc))
            return
        except Exception as exc:  # noqa: BLE001
            logger().exception("evaluation task")
            self.task_done.emit(task.token, None, f"internal error: {type(exc).__name__}: {exc}")
            return
        self.task_done.emit(task.token, values, None)

    def _evaluate(self, req: EvalRequest) -> EvalResult:
        t0 = time.perf_counter()
        self.evaluations += 1
        graph = req.graph
        self.cache.begin(transient=req.transient)
        proxy = req.proxy if not req.full else 1      # a full evaluation is never a proxy
        ev: Evaluator | None = None        # the evaluator the primary ran in, if it ran
        res = EvalResult(req.owner, req.generation, req.primary, full=req.full, proxy=proxy, graph=graph)
        if req.primary is not None and req.primary[0] in graph.nodes:
            if req.drag and req.proxy > 1 and not req.full and self._evaluate_remote(req, res, t0):
                return res
            evaluators: list[Evaluator] = []
            try:
                # a graph that cannot run at the proxy size (a layer of a fixed
                # size, say) runs this frame at full resolution
                if proxy == 1:
                    FRAMES.count_from()
                try:
                    values, _, _ = evaluate_targets(graph, self.cache, [req.primary], proxy, evaluators)
                finally:
                    if proxy == 1:
                        self._note_full_frame(FRAMES.counted(), evaluators)
                res.value = res.values[req.primary] = values[req.primary]
            except NodeError as exc:
                res.error = str(exc)
                res.failed[exc.node_id] = exc.reason
            except NeucompError as exc:
                res.error = str(exc)
            ev = evaluators[-1]         # the one that ran last, failed or not
            res.proxy = ev.proxy
            res.report = ev.last_report
            _merge(res.runs, ev.last_report)
        elif req.primary is not None:
            res.error = f"no node '{req.primary[0]}' to show"
        if req.full and not self.has_pending(req.owner):
            # The frame first (after a drag, the full-resolution one the user waits for); the
            # rest of the pass, every output and its thumbnail, can take several times as long.
            self.finished.emit(EvalResult(req.owner, req.generation, req.primary, value=res.value, error=res.error,
                                          failed=dict(res.failed), report=res.report, runs=dict(res.runs),
                                          values=dict(res.values), proxy=res.proxy, partial=True, graph=graph,
                                          wall_ms=(time.perf_counter() - t0) * 1000.0))
        if req.full:
            if ev is None:
                ev = Evaluator(graph, cache=self.cache, proxy=proxy)
            for node_id in graph.topological_order():
                node = graph.nodes[node_id]
                if not node.schema.cacheable:
                    continue  # writers (save, export) run only when asked
                for port in node.schema.outputs:
                    if self.has_pending(req.owner):
                        res.complete = False
                        break
                    target = (node_id, port.name)
                    if target not in res.values:
                        if any(n in res.failed for n in graph.upstream(node_id) | {node_id}):
                            continue
                        try:
                            res.values[target] = ev.evaluate([target])[target]
                        except NodeError as exc:
                            res.failed.setdefault(exc.node_id, exc.reason)
                            continue
                        except NeucompError:
                            continue
                        finally:
                            _merge(res.runs, ev.last_report)
                    if port.type in PICTURE_TYPES:
                        try:
                            res.thumbnails[target] = thumbnail_for(res.values[target], req.thumb_size)
                        except Exception:  # noqa: BLE001 - a value without a picture
                            res.thumbnails[target] = None
                if not res.complete:
                    break
        if req.full and res.complete and req.primary is not None and res.error is None:
            self._prime(req)
        res.wall_ms = (time.perf_counter() - t0) * 1000.0
        return res

    def _evaluate_remote(self, req: EvalRequest, res: EvalResult, t0: float) -> bool:
        """A drag's proxy frame in the engine process: True when it answered with the value.
        The first drag of :data:`ENGINE_AFTER_FRAMES` proxy frames or more starts the process
        (primed with that frame's graph: a few clicks' drags do not pay for a second engine),
        and this thread evaluates the frames until it is ready."""
        if self.engine is None:
            self._drag_frames = self._drag_frames + 1 if req.transient else 1    # a drag's first frame
            if self._drag_frames < ENGINE_AFTER_FRAMES:
                return False
            self.prepare_engine(req.graph, req.primary, req.proxy)
        with self._engine_lock:
            engine = self.engine
            outcome = None if engine is None else engine.evaluate(req.graph, [req.primary], req.proxy,
                                                                  transient=req.transient)
        if outcome is None or outcome.error is not None:
            return False        # this thread evaluates it (and gives any error its own way)
        res.value = res.values[req.primary] = outcome.values[req.primary]
        res.proxy, res.report, res.remote = outcome.proxy, outcome.report, True
        if not self._buffers_reserved:
            # The frame after this drag is evaluated here, at full resolution, while the cache
            # still holds the frame before it: its buffers are made now, not faulted in then
            # (a 4K frame's are 370 MB; docs/performance.md, session 19).
            self._buffers_reserved = True
            FRAMES.reserve(self._full_frame_buffers)
        _merge(res.runs, outcome.report)
        res.wall_ms = (time.perf_counter() - t0) * 1000.0
        return True

    def _note_full_frame(self, buffers: dict, evaluators: list) -> None:
        """After a primary evaluated here at full resolution: the frame buffers it took, for the
        drag in the engine process to have made ahead (:meth:`_evaluate_remote`)."""
        if evaluators and evaluators[-1].proxy == 1 and buffers:
            self._full_frame_buffers = buffers
            self._buffers_reserved = False

    def _prime(self, req: EvalRequest) -> None:
        """After a full evaluation: the engine process evaluates the primary too, at the drag's
        proxy scale, so that a drag's frames find everything upstream cached there."""
        with self._engine_lock:
            if self.engine is not None and req.drag_proxy > 1:
                self.engine.prime(req.graph, [req.primary], req.drag_proxy)


def _merge(runs: dict[str, NodeRun], report: EvalReport) -> None:
    for node_id, run in report.runs.items():
        if node_id not in runs or (runs[node_id].cached and not run.cached):
            runs[node_id] = run


_shared: tuple[QThread, EvalWorker] | None = None


def shared_worker() -> EvalWorker:
    """The process's one evaluation worker (started on first use)."""
    global _shared
    if _shared is None:
        thread = QThread()
        thread.setObjectName("neucomp-evaluation")
        worker = EvalWorker()
        worker.moveToThread(thread)
        thread.start()
        _shared = (thread, worker)
        app = QCoreApplication.instance()
        if app is not None:
            app.aboutToQuit.connect(stop_shared_worker)
        atexit.register(stop_shared_worker)
    return _shared[1]


def stop_shared_worker() -> None:
    """Stop the worker thread (at exit); waits for a running evaluation."""
    global _shared
    if _shared is None:
        return
    thread, worker = _shared
    thread.quit()
    thread.wait(10000)
    worker.close_engine()
    _shared = None


class EvalService(QObject):
    """A window's access to the worker.

    :meth:`schedule` may be called many times per event-loop turn (one edit
    emits several events); the snapshot and the request are made once, on
    the next turn.  :attr:`result_ready` delivers results on the GUI thread.
    """

    result_ready = Signal(object)     # EvalResult
    _ids = itertools.count(1)

    def __init__(self, copy_graph: Callable[[], Graph], parent=None) -> None:
        super().__init__(parent)
        self.owner = next(self._ids)
        self.worker = shared_worker()
        self._copy_graph = copy_graph
        self.primary: tuple[str, str] | None = None
        #: the proxy scale the window's next drag would use (the engine process is primed at it)
        self.drag_proxy: Callable[[], int] | None = None
        self.generation = 0
        self.delivered = 0
        self.last: EvalResult | None = None
        self._full = False
        self._transient = True     # AND of the schedule() calls since the last request
        self._drag = True          # likewise
        self._proxy: int | None = None  # smallest proxy scale asked since the last request
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(0)
        self._timer.timeout.connect(self._submit)
        self.worker.finished.connect(self._on_finished)
        self.worker.task_done.connect(self._on_task_done)
        self._tasks: dict[int, Callable] = {}
        self._task_ids = itertools.count(1)
        self.busy = False
        self._waiting = False
        self._min_generation = 0
        #: called when an answer leaves the worker free with nothing newer to evaluate: the viewer
        #: applies a drag's newest mouse position there (its edits are otherwise at most
        #: MOVE_INTERVAL_MS apart), so the worker starts the next frame at once instead of idling
        #: until the next timed edit (a drag's proxy frames take less than that interval)
        self.before_next: Callable[[], None] | None = None
        self._now = False

    def schedule(self, full: bool = True, transient: bool = False, proxy: int = 1, drag: bool = False) -> None:
        """Ask for an evaluation of the current graph soon (coalesced).

        ``transient``: a frame of a drag, whose new outputs no later frame
        will reuse (:class:`nodes.frame_cache.FrameCache`); coalesced requests are transient
        only if all of them are.  ``proxy``: evaluate the primary output at
        1/proxy of the photo's resolution (a drag frame; a full request is
        always full resolution); coalesced requests take the smallest scale.  ``drag``: a frame
        of a drag (coalesced requests are one only if all of them are), which the engine
        process evaluates when it can (:mod:`nodes.engine_process`).
        """
        self._full = self._full or full
        self._transient = self._transient and transient
        self._drag = self._drag and drag
        self._proxy = proxy if self._proxy is None else min(self._proxy, proxy)
        if self._now:
            self._waiting = True
        elif not self._timer.isActive():
            self._timer.start()

    def _submit(self) -> None:
        if self.busy:
            # one request is in flight: snapshot when it is answered, so a
            # drag copies the graph once per frame, not once per mouse move
            self._waiting = True
            return
        self._waiting = False
        self.generation += 1
        request = EvalRequest(self.owner, self.generation, self._copy_graph(), self.primary, full=self._full,
                              transient=self._transient and not self._full, proxy=self._proxy or 1,
                              drag_proxy=self.drag_proxy() if self._full and self.drag_proxy else 1,
                              drag=self._drag and not self._full)
        self._full = False
        self._transient = True     # nothing asked since this request
        self._drag = True
        self._proxy = None
        self.busy = True
        self.worker.submit(request)

    def run_task(self, targets: list, graph: Graph, callback: Callable[[dict | None, str | None], None]) -> None:
        """Evaluate ``targets`` of ``graph`` (a copy) once on the worker, e.g.
        an export node; ``callback(values, error)`` runs on the GUI thread."""
        token = next(self._task_ids)
        self._tasks[token] = callback
        self.worker.submit_task(EvalTask(self.owner, graph, targets, token))

    def reset(self) -> None:
        """A new graph was opened: answers to older requests are dropped."""
        self._min_generation = self.generation + 1

    @Slot(object)
    def _on_finished(self, result: EvalResult) -> None:
        if result.owner != self.owner:
            return
        if result.partial:      # the frame ahead of its full pass: shown, the request still runs
            if result.generation >= self._min_generation:
                self.result_ready.emit(result)
            return
        if result.generation == self.generation:
            self.busy = False
            if self.before_next is not None and not self._waiting and result.generation >= self._min_generation:
                self._now = True                # what it schedules goes below, not after a timer
                try:
                    self.before_next()
                except Exception:  # noqa: BLE001 - a failed move must not lose this answer
                    logger().exception("applying a drag's move when its frame was answered")
                finally:
                    self._now = False
        if result.generation < self._min_generation:
            if self._waiting and not self.busy:
                self._submit()
            return
        # Ask for the newest state before showing this answer: the worker
        # evaluates the next frame while this thread converts and paints.
        if self._waiting and not self.busy:
            self._submit()
        self.delivered += 1
        self.last = result
        self.result_ready.emit(result)

    @Slot(int, object, object)
    def _on_task_done(self, token: int, values, error) -> None:
        callback = self._tasks.pop(token, None)
        if callback is not None:
            callback(values, error)

    def wait_idle(self, timeout_s: float = 30.0) -> bool:
        """Process events until the newest request has been answered (tests, bench)."""
        app = QCoreApplication.instance()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            app.processEvents()
            if not self._timer.isActive() and not self.busy and not self._waiting:
                return True
            time.sleep(0.002)
        return False
