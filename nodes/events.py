"""Plain-Python events from the engine, for listeners such as the app's
views.  A listener is any callable taking one :class:`GraphEvent`.

Long work inside one node run (an object's PRT precomputation) reports on
:data:`progress_events`, one emitter for the process (evaluations run on
copies of a graph, whose own emitters have no listeners), through a
:class:`NodeProgress`: ``node_progress`` events whose detail holds
``what`` (e.g. "PRT precomputation of mug.obj"), ``fraction`` (0 to 1,
never decreasing), ``stage``, ``done`` (True on the last event of the
work, finished, failed or cancelled) and ``cancel`` (a callable: the next
progress report of that work raises :class:`renderer.cancel.Cancelled`).
Events come from the thread that evaluates: a GUI must hand them over to
its own thread.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, Callable

EVENT_KINDS = (
    "node_added", "node_removed", "link_added", "link_removed", "param_changed",
    "override_changed", "bypass_changed", "output_changed", "node_failed", "ui_changed", "node_progress",
    "keys_changed", "frame_changed",
)


@dataclass(frozen=True)
class GraphEvent:
    """Something changed.  ``kind`` is one of :data:`EVENT_KINDS`; ``node_id``
    names the node; ``detail`` carries the port, parameter, link or error."""

    kind: str
    node_id: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)


Listener = Callable[[GraphEvent], None]


class EventEmitter:
    """A list of listeners called in order; a failing listener does not stop
    the others, and its exception is kept in ``listener_errors``."""

    def __init__(self) -> None:
        self._listeners: list[Listener] = []
        self.listener_errors: list[BaseException] = []

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Add ``listener``; returns a function that removes it."""
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener) if listener in self._listeners else None

    def emit(self, event: GraphEvent) -> None:
        for listener in list(self._listeners):
            try:
                listener(event)
            except Exception as exc:  # a broken view must not break the engine
                self.listener_errors.append(exc)


#: The process's progress events of long work in node runs (see the module notes).
progress_events = EventEmitter()


class NodeProgress:
    """The ``progress(fraction, stage)`` callback of one long piece of work in
    a node run, reporting on :data:`progress_events` (or ``emitter``).

    Call it as the work goes; :meth:`cancel` (from any thread) makes its
    next call raise :class:`renderer.cancel.Cancelled`; :meth:`close` sends
    the last event (``done``) if any was sent.  Use it as a context manager
    to close it whatever happens.

    Parameters
    ----------
    node_id : str
        The node whose run does the work.
    what : str
        What the work is, for a progress bar's label and the cancel message.
    """

    def __init__(self, node_id: str, what: str, emitter: EventEmitter | None = None) -> None:
        self.node_id = node_id
        self.what = what
        self.emitter = progress_events if emitter is None else emitter
        self.fraction = 0.0
        self.stage = ""
        self.reports = 0
        self._cancel = threading.Event()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def cancel(self) -> None:
        """Ask the work to stop at its next progress report."""
        self._cancel.set()

    def __call__(self, fraction: float, stage: str) -> None:
        if self._cancel.is_set():
            from renderer.cancel import Cancelled
            raise Cancelled(f"{self.what} cancelled at {100.0 * self.fraction:.0f} %; nothing of it was kept "
                            f"(it runs again on the next evaluation)")
        self.fraction = max(self.fraction, float(fraction))
        self.stage = stage
        self.reports += 1
        self._emit(False)

    def close(self) -> None:
        """Send the ``done`` event, if the work reported at all."""
        if self.reports:
            self._emit(True)

    def __enter__(self) -> "NodeProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _emit(self, done: bool) -> None:
        self.emitter.emit(GraphEvent("node_progress", self.node_id, {
            "what": self.what, "fraction": self.fraction, "stage": self.stage, "done": done,
            "cancelled": self._cancel.is_set(), "cancel": self.cancel}))
