"""The engine in a process of its own, for a drag's frames (issue 21).

In the app the engine shares its process with the GUI thread, and so its
GIL: every return from a C call (PyOpenGL's, numpy's, onnxruntime's) waits
while the GUI thread runs Python or a Qt call that keeps the GIL.  Session 15
measured the engine's stages at about twice their headless time there.  An
:class:`EngineProcess` is a second Python process that evaluates graphs sent
to it and hands the values back through shared memory, so that a drag's
frames run beside the GUI without sharing its GIL.

The protocol is one request at a time over a socket pair (pickles framed by
:mod:`multiprocessing.connection`); the values' array data travel out of band
(pickle protocol 5) in a shared-memory segment the child owns and grows, and
the parent copies them out before it sends the next request, so no array it
hands on aliases memory the child will write again.  What a value loses on
the way: :func:`renderer.layer_support.known_support` of a top-level array is
carried; marks on arrays inside other values are not (they are hints: a
reader without one looks at every pixel).  A composite's photo box
(:func:`renderer.layer_support.known_photo_box`) is carried too, its photo
stood for by one small array per photo of the child's, so the viewer's
encoder converts a drag's frames only where they changed.

The child is an accelerator, never a dependency: the caller evaluates in its
own process whenever the child is not ready, is busy, or answers with any
error (so errors always come from the caller's own evaluation), and a child
that dies, does not answer in time or cannot read a request (a value of a node
type it lacks) is not used again.  POSIX only (the
socket is passed by file descriptor); :func:`enabled` is false elsewhere and
when ``NEUCOMP_ENGINE_PROCESS=0``.
"""
from __future__ import annotations

import logging
import os
import pickle
import socket
import subprocess
import sys
import time
import weakref
from dataclasses import dataclass, field
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path
from typing import Any

import numpy as np

from .evaluate import EvalReport, evaluate_targets

#: the child's output cache (bytes): a drag's frames and what they read upstream
CHILD_CACHE_BYTES = 1 << 30
#: seconds an answer may take before the child is given up (its first frame of a graph
#: evaluates everything upstream of the target)
ANSWER_TIMEOUT_S = 60.0
_ALIGN = 64
_log = logging.getLogger(__name__)


def enabled() -> bool:
    """Whether the app may use an engine process: POSIX, and ``NEUCOMP_ENGINE_PROCESS`` not 0."""
    return os.name == "posix" and os.environ.get("NEUCOMP_ENGINE_PROCESS", "1").strip() not in ("0", "off", "no")


@dataclass
class RemoteOutcome:
    """One answer of the child.

    ``values`` maps each asked ``(node, port)`` to its value (arrays copied into this
    process); ``error`` is the evaluation's message (a :class:`~nodes.errors.NodeError`'s
    or another :class:`~renderer.errors.NeucompError`'s), with ``failed`` its node and
    reason; ``proxy`` the scale the values were evaluated at (a proxy evaluation the graph
    refused ran at full resolution, 1); ``report`` the child's per-node timings."""

    values: dict = field(default_factory=dict)
    report: EvalReport = field(default_factory=EvalReport)
    error: str | None = None
    failed: dict[str, str] = field(default_factory=dict)
    proxy: int = 1
    child_ms: float = 0.0        #: the child's wall time for the request, ms
    transfer_ms: float = 0.0     #: copying the arrays out of the shared segment, ms


class EngineProcess:
    """A child process that evaluates graphs (one request at a time).

    Every method is for one thread (the app's evaluation worker).  ``start`` returns at
    once; the child imports the engine in the background and :meth:`ready` turns true
    when it has said so."""

    def __init__(self) -> None:
        self._conn: Connection | None = None
        self._proc: subprocess.Popen | None = None
        self._ready = False
        self._dead = False
        self._outstanding = 0          # answers still to come (primes whose answer is dropped)
        self._pending_prime = None     # a prime asked before the child was up
        self._segment: SharedMemory | None = None
        # per photo of the child's (its token), the array this process's marks name for it
        self._photo_stand_ins: dict[int, np.ndarray] = {}
        self.frames = 0                 #: requests answered with values
        self.failures: list[str] = []   #: why the child was given up, if it was

    def start(self) -> None:
        if self._proc is not None:
            return
        parent, child = socket.socketpair()
        root = str(Path(__file__).resolve().parent.parent)
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "nodes.engine_process", str(child.fileno())],
                                          pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL,
                                          stdout=subprocess.DEVNULL, env=env, cwd=os.getcwd())
        except OSError as exc:
            self._give_up(f"could not start: {exc}")
            parent.close()
            return
        finally:
            child.close()
        self._conn = Connection(parent.detach())
        self._outstanding = 1          # the "ready" message

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    @property
    def alive(self) -> bool:
        return self._proc is not None and not self._dead

    def ready(self) -> bool:
        """True when the child is up and idle (answers to earlier primes are drained)."""
        if not self.alive:
            return False
        try:
            while self._outstanding and self._conn.poll(0):
                self._receive()
        except (EOFError, OSError) as exc:
            self._give_up(f"lost: {exc}")
            return False
        if self._ready and self._pending_prime is not None:
            message, self._pending_prime = self._pending_prime, None
            self._send(message)
        return self._ready and self._outstanding == 0

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for :meth:`ready` (benchmarks and tests)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.ready():
                return True
            if not self.alive:
                return False
            self._conn.poll(min(0.05, max(0.0, end - time.monotonic())))
        return self.ready()

    def prime(self, graph, targets: list, proxy: int = 1) -> None:
        """Evaluate ``targets`` in the child at the proxy scale ``proxy`` into its cache's
        lasting tier, answer dropped, so that the next drag's first frame there finds
        everything upstream cached.  Asked before the child is up, it is sent when it is; a
        newer prime that reaches the child first replaces it."""
        self._pending_prime = ("prime", graph, list(targets), int(proxy))
        self.ready()                    # sent now if the child is up, else once it is

    def evaluate(self, graph, targets: list, proxy: int = 1, transient: bool = True) -> RemoteOutcome | None:
        """Evaluate ``targets`` of ``graph`` (a copy the caller no longer edits) in the child.
        None when the child cannot answer (not ready, busy, lost, or too slow: it is then
        given up); the caller evaluates itself."""
        if not self.ready():
            return None
        t0 = time.perf_counter()
        if not self._send(("eval", graph, list(targets), int(proxy), bool(transient))):
            return None
        try:
            if not self._conn.poll(ANSWER_TIMEOUT_S):
                self._give_up(f"no answer in {ANSWER_TIMEOUT_S:g} s")
                return None
            outcome = self._receive()
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            self._give_up(f"lost: {type(exc).__name__}: {exc}")
            return None
        if outcome is not None and outcome.error is None:
            self.frames += 1
        if outcome is not None:
            outcome.report.total_ms = (time.perf_counter() - t0) * 1000.0
        return outcome

    def close(self) -> None:
        """Stop the child (it also stops when this process's end of the socket closes)."""
        proc, conn = self._proc, self._conn
        self._dead = True
        if conn is not None:
            try:
                conn.send_bytes(pickle.dumps(("stop",)))
            except OSError:
                pass
            conn.close()
        if proc is not None:
            try:
                proc.wait(3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(3.0)
        self._close_segment()

    # ------------------------------------------------------------ protocol
    def _send(self, message) -> bool:
        try:
            data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # noqa: BLE001 - this graph cannot go (a value of a plugin's, say)
            _log.info("the engine process cannot take this request: %s: %s", type(exc).__name__, exc)
            return False
        try:
            self._conn.send_bytes(data)
        except OSError as exc:
            self._give_up(f"could not send: {type(exc).__name__}: {exc}")
            return False
        self._outstanding += 1
        return True

    def _receive(self) -> RemoteOutcome | None:
        message = pickle.loads(self._conn.recv_bytes())
        self._outstanding -= 1
        kind = message[0]
        if kind == "ready":
            self._ready = True
            return None
        if kind == "dropped":          # a prime's answer
            return None
        if kind == "failed":           # a request the child could not read: nor will it the next ones
            self._give_up(f"could not read a request: {message[1]}")
            return RemoteOutcome(error=f"the engine process could not read the request: {message[1]}")
        _, payload = message
        out = RemoteOutcome(report=payload["report"], error=payload["error"], failed=payload["failed"],
                            proxy=payload["proxy"], child_ms=payload["child_ms"])
        if payload["values"] is not None:
            t = time.perf_counter()
            buffers = [self._copy_out(payload["segment"], offset, size) for offset, size in payload["buffers"]]
            values = pickle.loads(payload["values"], buffers=buffers)
            self._mark(values, payload["support"])
            out.values = values
            out.transfer_ms = (time.perf_counter() - t) * 1000.0
        return out

    def _mark(self, values: dict, marks: dict) -> None:
        """Record on the arrays that came what the child recorded on its own (:func:`_marks`)."""
        from renderer.layer_support import mark_photo_box, mark_support
        for key, (support, photo) in marks.items():
            if support is not None:
                mark_support(values[key], support)
            if photo is not None:
                token, box = photo
                stand_in = self._photo_stand_ins.pop(token, None)
                if stand_in is None:
                    stand_in = np.zeros(0, np.float32)
                self._photo_stand_ins[token] = stand_in     # the newest last
                while len(self._photo_stand_ins) > 4:
                    self._photo_stand_ins.pop(next(iter(self._photo_stand_ins)))
                mark_photo_box(values[key], stand_in, box)

    def _copy_out(self, name: str, offset: int, size: int) -> np.ndarray:
        if self._segment is None or self._segment.name != name.lstrip("/"):
            self._close_segment()
            self._segment = SharedMemory(name=name)
            # the child owns the segment and unlinks it; this process's tracker must not
            _untrack(self._segment)
        out = np.empty(size, np.uint8)
        np.copyto(out, np.frombuffer(self._segment.buf, np.uint8, size, offset))
        return out

    def _close_segment(self) -> None:
        if self._segment is not None:
            try:
                self._segment.close()
            except BufferError:        # a view still open: the mapping goes with the process
                pass
            self._segment = None

    def _give_up(self, why: str) -> None:
        self.failures.append(why)
        if not self._dead:
            _log.warning("the engine process is not used any more: %s", why)
        self._dead = True
        if self._proc is not None and self._proc.poll() is None:
            try:        # a child that still reads its socket stops and frees its segment itself
                self._conn.send_bytes(pickle.dumps(("stop",)))
                self._proc.wait(1.0)
            except (OSError, subprocess.TimeoutExpired):
                self._proc.kill()
                self._proc.wait(3.0)


class _PhotoTokens:
    """A number for each photo array of the child's that a composite's photo box names, the same
    while that array lives (an ``id`` alone may come back for another array)."""

    def __init__(self) -> None:
        self._by_id: dict[int, tuple] = {}
        self._next = 1

    def token(self, photo: np.ndarray) -> int:
        entry = self._by_id.get(id(photo))
        if entry is None or entry[0]() is not photo:
            self._by_id = {k: e for k, e in self._by_id.items() if e[0]() is not None}
            entry = self._by_id[id(photo)] = (weakref.ref(photo), self._next)
            self._next += 1
        return entry[1]


def _marks(values: dict, photos: _PhotoTokens) -> dict:
    """Per top-level array of ``values``, its :func:`~renderer.layer_support.known_support` box and
    its :func:`~renderer.layer_support.known_photo_box` as ``(photo token, box)`` (None when
    unmarked); arrays with neither are left out."""
    from renderer.layer_support import known_photo_box, known_support
    out = {}
    for key, value in values.items():
        if isinstance(value, np.ndarray):
            support, photo = known_support(value), known_photo_box(value)
            if support is not None or photo is not None:
                out[key] = (support, None if photo is None else (photos.token(photo[0]), photo[1]))
    return out


def _untrack(segment: SharedMemory) -> None:
    try:
        resource_tracker.unregister(segment._name, "shared_memory")  # noqa: SLF001 - Python 3.11 has no track=False
    except Exception:  # noqa: BLE001 - nothing registered: nothing to undo
        pass


def _serve(fd: int) -> None:
    """The child's loop: answer requests on the socket ``fd`` until "stop" or its end closes."""
    from .errors import NodeError
    from .frame_cache import FrameCache
    from renderer.errors import NeucompError
    conn = Connection(fd)
    photos = _PhotoTokens()
    cache = FrameCache(CHILD_CACHE_BYTES)
    segment: SharedMemory | None = None
    from renderer.numba_cache import warm_frame_kernels
    try:
        warm_frame_kernels()            # numba's start and the kernels' loading, before the first frame
    except Exception as exc:  # noqa: BLE001 - a frame that needs them reports the error itself
        _log.warning("engine process: the compiled kernels did not load (%s)", exc)
    conn.send_bytes(pickle.dumps(("ready",)))
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            break
        try:
            message = pickle.loads(data)
        except Exception as exc:  # noqa: BLE001 - a graph of node types this process lacks, say
            conn.send_bytes(pickle.dumps(("failed", f"{type(exc).__name__}: {exc}")))
            continue
        if message[0] == "stop":
            break
        if message[0] == "prime":
            _, graph, targets, proxy = message
            if not conn.poll(0):        # nothing newer waiting: this state is the one to prime
                cache.begin(transient=False)
                try:
                    evaluate_targets(graph, cache, targets, proxy)
                except Exception:  # noqa: BLE001 - a drag frame then evaluates in the parent
                    pass
            conn.send_bytes(pickle.dumps(("dropped",)))
            continue
        _, graph, targets, proxy, transient = message
        t0 = time.perf_counter()
        cache.begin(transient=transient)
        payload: dict[str, Any] = {"values": None, "buffers": [], "segment": None, "support": {}, "error": None,
                                   "failed": {}, "proxy": proxy, "report": EvalReport()}
        values = None
        try:
            values, ev, payload["proxy"] = evaluate_targets(graph, cache, targets, proxy)
            payload["report"] = ev.last_report
        except NodeError as exc:
            payload["error"], payload["failed"] = str(exc), {exc.node_id: exc.reason}
        except NeucompError as exc:
            payload["error"] = str(exc)
        except Exception as exc:  # noqa: BLE001 - the parent evaluates itself and reports it
            payload["error"] = f"internal error: {type(exc).__name__}: {exc}"
        if values is not None:
            raw: list[pickle.PickleBuffer] = []
            payload["values"] = pickle.dumps(values, protocol=5, buffer_callback=raw.append)
            payload["support"] = _marks(values, photos)
            spans, total = [], 0
            for b in raw:
                size = b.raw().nbytes
                spans.append((total, size))
                total += -(-size // _ALIGN) * _ALIGN
            if segment is None or segment.size < total:
                if segment is not None:
                    segment.close()
                    segment.unlink()
                segment = SharedMemory(create=True, size=max(1, int(total * 1.25)))
            for b, (offset, size) in zip(raw, spans):
                np.frombuffer(segment.buf, np.uint8, size, offset)[:] = np.frombuffer(b.raw(), np.uint8)
            payload["buffers"], payload["segment"] = spans, segment.name
        payload["child_ms"] = (time.perf_counter() - t0) * 1000.0
        conn.send_bytes(pickle.dumps(("result", payload), protocol=pickle.HIGHEST_PROTOCOL))
    if segment is not None:
        segment.close()
        segment.unlink()


if __name__ == "__main__":
    _serve(int(sys.argv[1]))
