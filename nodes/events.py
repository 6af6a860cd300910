"""Plain-Python events from the engine, for listeners such as the app's
views.  A listener is any callable taking one :class:`GraphEvent`."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

EVENT_KINDS = (
    "node_added", "node_removed", "link_added", "link_removed", "param_changed",
    "override_changed", "bypass_changed", "output_changed", "node_failed", "ui_changed",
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
