"""Running independent branches of a graph at the same time.

When a node reads two or more upstream nodes that still have to run (in
the default graph: the Blend node's shadow-net and reflection-net
branches), :class:`BranchRunner` runs them on separate threads and gives
each its share of the CPU threads (``ExecContext.threads``), as Nuke's and
Blender's compositors run independent nodes side by side.  onnxruntime,
numpy and OpenCV release the GIL in their loops, so two network branches
overlap for real.

Rules that keep the results those of a one-thread evaluation:

- only branches worth it run apart: one whose node took under
  :data:`CHEAP_BRANCH_MS` the last time it ran with this cache (the app's
  worker shares one across its evaluations) runs first, on the evaluating
  thread (a bypassed node, a resampling), so the heavy branch beside it
  keeps all the threads;
- a node runs at most once per evaluation: a branch that needs a node
  another branch is running waits for it (:class:`FlightTable`);
- nodes with ``thread_bound`` (the PRT render's OpenGL context) run on the
  evaluating thread, before the branches that need them are handed out, and
  so do nodes that several branches need (with all the threads);
- cache hits found while planning are kept for the evaluation, so a node
  the cache evicts meanwhile is not run again (on a branch thread);
- a branch handed to the pool that no pool thread has started yet is run
  by the evaluating thread itself (its pool task is cancelled), so nested
  branches cannot deadlock, and when :meth:`BranchRunner.input_values`
  returns no branch work is left behind (the next evaluation never meets
  a stale one).
"""
from __future__ import annotations

import os
import threading
import weakref
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from .errors import NodeError

#: A branch whose node took less than this (milliseconds) the last time it ran
#: is not worth a thread of its own: it runs first, on the evaluating thread.
CHEAP_BRANCH_MS = 2.0

_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def machine_threads() -> int:
    """The CPU threads this process may use (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max(2, machine_threads()), thread_name_prefix="neucomp-branch")
        return _POOL


class Flight:
    """One node's run in progress within one evaluation: its outputs or its error, once done."""

    def __init__(self) -> None:
        self._done = threading.Event()
        self._outputs: dict[str, Any] | None = None
        self._error: BaseException | None = None

    def finish(self, outputs: dict[str, Any]) -> None:
        self._outputs = outputs
        self._done.set()

    def fail(self, error: BaseException) -> None:
        self._error = error
        self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def result(self) -> dict[str, Any]:
        """Wait for the run; its outputs, or its error raised again."""
        self._done.wait()
        if self._error is not None:
            raise self._error
        return self._outputs


class FlightTable:
    """The nodes started in one evaluation, by node id."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._flights: dict[str, Flight] = {}

    def claim(self, node_id: str) -> tuple[Flight, bool]:
        """The node's flight and whether the caller owns it (must run the node and
        then call ``finish`` or ``fail``); a caller that does not own it waits on
        ``result()``."""
        with self._lock:
            flight = self._flights.get(node_id)
            if flight is not None:
                return flight, False
            flight = self._flights[node_id] = Flight()
            return flight, True

    def settle(self, node_id: str, outputs: dict[str, Any]) -> None:
        """Record outputs found in the cache while planning, so that the branches
        get them even if the cache evicts them meanwhile (unless a run is already
        recorded)."""
        with self._lock:
            if node_id not in self._flights:
                flight = self._flights[node_id] = Flight()
                flight.finish(outputs)

    def finished(self, node_id: str) -> bool:
        with self._lock:
            flight = self._flights.get(node_id)
        return flight is not None and flight.done


class _Branch:
    """One upstream node handed to the pool; whoever claims it first runs it."""

    def __init__(self, node_id: str) -> None:
        self.node_id = node_id
        self._claimed = False
        self._lock = threading.Lock()
        self.future: Future | None = None
        self.on_pool = False          # a pool thread claimed it (so wait for that thread)

    def claim(self, on_pool: bool = False) -> bool:
        with self._lock:
            if self._claimed:
                return False
            self._claimed = True
            self.on_pool = on_pool
            return True


def _is_tied(node_id: str, graph, sources: dict[str, list[str]], tied: dict[str, bool]) -> bool:
    """Whether the node is thread-bound or fed by a thread-bound node (memoised in ``tied``)."""
    if node_id not in tied:
        tied[node_id] = graph.node(node_id).schema.thread_bound or any(
            _is_tied(src, graph, sources, tied) for src in sources[node_id])
    return tied[node_id]


class BranchRunner:
    """An evaluator's branch scheduling (see the module docstring).

    Parameters
    ----------
    evaluator : nodes.evaluate.Evaluator
        Provides ``_outputs``, ``_port_value``, ``read_links``, ``node_key``,
        ``cache``, ``graph`` and ``recent_run_ms`` (milliseconds of a node's
        last run with that cache).
    threads : int
        CPU threads of the whole evaluation (shared out among branches).
    parallel : bool
        False evaluates every input in turn on the calling thread.
    """

    def __init__(self, evaluator, threads: int, parallel: bool = True) -> None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        # weakly: an evaluator and its runner would otherwise be a reference cycle, which only
        # the cyclic garbage collector frees; the app makes an evaluator a frame, and each kept
        # its frame's outputs (flights, last values) until a collection, so a drag's frames could
        # not hand their memory on (renderer.frame_buffers) and wrote into fresh pages
        self.ev = weakref.proxy(evaluator)
        self.total = threads
        self.parallel = parallel
        self.flights = FlightTable()
        self._local = threading.local()
        self._running = 0                  # branches running now, on any thread
        self._running_lock = threading.Lock()

    def reset(self) -> None:
        """Start a new evaluation (a fresh flight table)."""
        self.flights = FlightTable()

    def on_pool_thread(self) -> bool:
        """Whether the calling thread is one of the branch pool's."""
        return getattr(self._local, "on_pool", False)

    def threads(self) -> int:
        """CPU threads of the node now running on the calling thread: all of them
        outside branches; inside one, an equal share among the branches running at
        this moment (a branch that starts beside a short one that has finished gets
        them all)."""
        if not getattr(self._local, "in_branch", False):
            return self.total
        with self._running_lock:
            return max(1, self.total // max(1, self._running))

    # ----- scheduling --------------------------------------------------------
    def input_values(self, node_id: str, read: dict[str, tuple[str, str]], report, memo) -> dict[str, Any]:
        """The values of the input ports ``read`` (port → (source node, port)) of
        ``node_id``, with the sources that still have to run run side by side."""
        ev = self.ev
        pending = self._pending(read, memo) if self.parallel else []
        if len(pending) >= 2:
            for first in self._run_first(pending, memo):
                ev._outputs(first, report, memo)
            pending = [n for n in pending if self._needs_run(n, memo)]
            heavy = [n for n in pending if not self._cheap(n)]
            if len(heavy) >= 2:
                for n in pending:
                    if n not in heavy:
                        ev._outputs(n, report, memo)
                self._run_side_by_side(heavy, report, memo)
        # Everything that had to run has run: these are cache hits or finished flights
        # (or, with fewer than two heavy branches, the ordinary evaluation in turn).
        return {port: ev._port_value(src, sport, report, memo) for port, (src, sport) in read.items()}

    def prefetch(self, targets: list, report, memo) -> None:
        """Before an evaluation of ``targets`` (``Evaluator.evaluate``'s), run side by side
        the heavy chains that no thread-bound node feeds.

        Branches are otherwise handed out where a node reads two pending inputs,
        and the nodes that a thread-bound node (PRT Render) or several branches
        need run first, one after the other.  In the default graph with a new
        photo that put the camera estimate, the light estimate, the object's
        PRT and the roughness network in a row on one core.  Here the upstream
        nodes of ``roots`` that will run and have nothing thread-bound above
        them are found; those that none of the others reads (the light
        estimate, the roughness network, the object) run side by side, each
        pulling its own inputs (a node two of them need runs once, the other
        waits: :class:`FlightTable`).  An error is left in its node's flight,
        raised when the evaluation reaches that node in its usual order.
        """
        if not self.parallel or self.total < 2:
            return
        try:
            heads = self._free_heads(targets, memo)
        except Exception:                     # noqa: BLE001 - a bad target is reported by the evaluation
            return
        if len(heads) >= 2:
            try:
                self._run_side_by_side(heads, report, memo)
            except Exception:                 # noqa: BLE001 - its flight holds it for the node's turn
                pass

    def _free_heads(self, targets: list, memo) -> list[str]:
        """The heavy nodes :meth:`prefetch` runs side by side.

        The graph's shape is walked first (no cache look-ups: a drag frame, where
        nothing upstream of PRT Render runs, then costs a few dict reads), and
        only the few candidate heads are looked up in the cache."""
        graph = self.ev.graph
        roots = [t if isinstance(t, str) else t[0] for t in targets
                 if isinstance(t, str) or t[1] not in graph.node(t[0]).overrides]
        # Methods, not nested recursive functions: one of those is a reference cycle
        # (the function and its own cell) holding this runner, and with it the last
        # frame's outputs in its flights, until the cyclic collector runs.
        sources: dict[str, list[str]] = {}
        for root in roots:
            self._visit_sources(root, graph, sources)
        tied: dict[str, bool] = {}
        free = [n for n in sources if not _is_tied(n, graph, sources, tied)]
        read_by_free = {src for n in free for src in sources[n]}
        heads = [n for n in free if n not in read_by_free and not self._cheap(n)]
        return [n for n in heads if self._needs_run(n, memo)] if len(heads) >= 2 else []

    def _visit_sources(self, node_id: str, graph, sources: dict[str, list[str]]) -> None:
        """Record in ``sources`` the nodes ``node_id`` reads from (not through overridden ports), and theirs."""
        if node_id in sources:
            return
        try:
            links = self.ev.read_links(node_id)
        except NodeError:                     # reported when the node is evaluated, in its turn
            links = {}
        sources[node_id] = [src for src, sport in links.values() if sport not in graph.node(src).overrides]
        for src in sources[node_id]:
            self._visit_sources(src, graph, sources)

    def _cheap(self, node_id: str) -> bool:
        ms = self.ev.recent_run_ms(node_id)
        return ms is not None and ms < CHEAP_BRANCH_MS

    def _needs_run(self, node_id: str, memo) -> bool:
        """Whether the node has yet to run in this evaluation; a cache hit found
        here is kept in the flight table (:meth:`FlightTable.settle`)."""
        node = self.ev.graph.node(node_id)
        if self.flights.finished(node_id):
            return False
        if not node.schema.cacheable:
            return True
        hit = self.ev.cache.get(self.ev.node_key(node_id, memo))
        if hit is None or not self.ev._has_pulled(node.schema, node_id, hit):
            return True                  # (a cached run that left out a lazy output pulled now: again)
        self.flights.settle(node_id, hit)
        return False

    def _pending(self, read: dict[str, tuple[str, str]], memo) -> list[str]:
        """Distinct source nodes of ``read`` (in port order) that must run: not
        cached, not finished, and read through at least one port that is not overridden."""
        out: list[str] = []
        for src, sport in read.values():
            if src in out or sport in self.ev.graph.node(src).overrides:
                continue
            if self._needs_run(src, memo):
                out.append(src)
        return out

    def _run_first(self, roots: list[str], memo) -> list[str]:
        """Nodes to run before the branches ``roots`` are handed out, dependencies
        first: the thread-bound ones, and those that two or more branches need
        (they then run once, with all the threads, instead of inside one branch
        while the others wait)."""
        needed_by: dict[str, int] = {}
        order: list[str] = []
        for root in roots:
            self._visit_first(root, set(), memo, needed_by, order)
        return [n for n in order
                if n not in roots and (needed_by[n] >= 2 or self.ev.graph.node(n).schema.thread_bound)
                or n in roots and self.ev.graph.node(n).schema.thread_bound]

    def _visit_first(self, node_id: str, seen: set[str], memo, needed_by: dict[str, int], order: list[str]) -> None:
        """:meth:`_run_first`'s walk: dependencies first into ``order``, counting in ``needed_by``
        how many branch walks reach each node."""
        if node_id in seen or not self._needs_run(node_id, memo):
            return
        seen.add(node_id)
        try:
            links = self.ev.read_links(node_id)
        except NodeError:                     # reported when the node is evaluated, in its turn
            links = {}
        for src, sport in links.values():
            if sport not in self.ev.graph.node(src).overrides:
                self._visit_first(src, seen, memo, needed_by, order)
        if node_id not in needed_by:
            order.append(node_id)
        needed_by[node_id] = needed_by.get(node_id, 0) + 1

    def _run_side_by_side(self, nodes: list[str], report, memo) -> None:
        # Every branch counts as running from here until it finishes, so the
        # branches share the threads from their start; the calling thread's own
        # branch is counted already when this is a branch inside a branch.
        nested = getattr(self._local, "in_branch", False)
        with self._running_lock:
            self._running += len(nodes) - (1 if nested else 0)
        branches = [_Branch(n) for n in nodes[1:]]
        try:
            pool = _pool()
            for b in branches:
                b.future = pool.submit(self._pool_branch, b, report, memo)
            self._in_branch(nodes[0], report, memo, counted_here=not nested)
            for b in branches:
                if b.claim():                     # no pool thread took it: run it here
                    b.future.cancel()
                    self._in_branch(b.node_id, report, memo)
                else:
                    b.future.result()
        finally:
            for b in branches:                    # leave nothing running behind us
                if b.claim():                     # never started (an error came first)
                    if b.future is not None:
                        b.future.cancel()
                    self._branch_done()
                elif b.on_pool:
                    try:
                        b.future.result()
                    except BaseException:         # noqa: BLE001 - its flight holds the error
                        pass

    def _pool_branch(self, branch: _Branch, report, memo) -> None:
        if branch.claim(on_pool=True):
            self._local.on_pool = True
            self._in_branch(branch.node_id, report, memo)

    def _in_branch(self, node_id: str, report, memo, counted_here: bool = True) -> None:
        """Run one branch on this thread; ``counted_here``: it ends its count in
        ``_running`` when done (not so for a branch inside a branch's own thread)."""
        outer = getattr(self._local, "in_branch", False)
        self._local.in_branch = True
        try:
            self.ev._outputs(node_id, report, memo)
        finally:
            self._local.in_branch = outer
            if counted_here:
                self._branch_done()

    def _branch_done(self) -> None:
        with self._running_lock:
            self._running -= 1
