"""The open work: one graph, the file it came from, and its undo stack.

The engine is Qt-free; the document subscribes to the graph's plain-Python
events (``graph.events.subscribe``) and re-emits each as the Qt signal
:attr:`Document.graph_event`.  Qt delivers a signal emitted on another
thread as a queued call on the document's (GUI) thread, so listeners always
run on the GUI thread.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QUndoStack

from nodes.graph import Graph
from nodes.graph_file import dumps_graph, load_graph, save_graph

from .commands import GraphCommand
from .errors_ui import error_message

UNTITLED = "Untitled"


class Document(QObject):
    """A graph being edited.

    Signals
    -------
    graph_replaced : a new graph was opened (views rebuild)
    graph_event(GraphEvent) : an edit of the current graph
    modified_changed(bool) : unsaved changes appeared or went away
    path_changed : the file name changed (title, recent files)
    refused(str, str) : an edit was refused: (title, message naming node/field)
    """

    graph_replaced = Signal()
    graph_event = Signal(object)
    modified_changed = Signal(bool)
    path_changed = Signal()
    refused = Signal(str, str)

    def __init__(self, graph: Graph | None = None, path: str | Path | None = None, parent=None) -> None:
        super().__init__(parent)
        self.undo_stack = QUndoStack(self)
        self.undo_stack.cleanChanged.connect(self._clean_changed)
        self.graph = Graph()
        self.path: Path | None = None
        self._unsubscribe = None
        self._forced_dirty = False
        self.loaded_text = ""
        self.replace(graph or Graph(), path)

    # ------------------------------------------------------------------ state
    def replace(self, graph: Graph, path: str | Path | None, *, modified: bool = False) -> None:
        """Make ``graph`` the open work (clears undo; ``modified`` marks it
        unsaved, e.g. a recovered autosave)."""
        if self._unsubscribe is not None:
            self._unsubscribe()
        self.graph = graph
        self.path = Path(path).resolve() if path else None
        self._unsubscribe = graph.events.subscribe(self.graph_event.emit)
        self.undo_stack.clear()
        self.undo_stack.setClean()
        self._forced_dirty = modified
        self.loaded_text = dumps_graph(graph)
        self.graph_replaced.emit()
        self.path_changed.emit()
        self.modified_changed.emit(self.is_modified())

    def is_modified(self) -> bool:
        return self._forced_dirty or not self.undo_stack.isClean()

    def display_name(self) -> str:
        return self.path.name if self.path else UNTITLED

    def base_dir(self) -> str | None:
        return self.graph.base_dir

    def _clean_changed(self, clean: bool) -> None:
        self.modified_changed.emit(self.is_modified())

    # ------------------------------------------------------------------ edits
    def execute(self, command: GraphCommand) -> bool:
        """Apply ``command`` and push it on the undo stack.  A refused edit
        emits :attr:`refused` (the window shows it) and changes nothing."""
        try:
            command.apply()
        except Exception as exc:  # noqa: BLE001 - the engine's refusal, shown to the user
            message, _ = error_message(exc)
            self.refused.emit(command.text(), message)
            return False
        self.undo_stack.push(command)
        return True

    def macro(self, text: str, commands: list[GraphCommand]) -> bool:
        """Apply several commands as one undo step (all or nothing)."""
        done: list[GraphCommand] = []
        try:
            for c in commands:
                c.apply()
                done.append(c)
        except Exception as exc:  # noqa: BLE001
            for c in reversed(done):
                c.undo()
            message, _ = error_message(exc)
            self.refused.emit(text, message)
            return False
        self.undo_stack.beginMacro(text)
        for c in commands:
            self.undo_stack.push(c)
        self.undo_stack.endMacro()
        return True

    # ------------------------------------------------------------------ files
    def open(self, path: str | Path) -> None:
        """Load a graph file; raises GraphFileError (naming file and field)
        and leaves the open work unchanged when it cannot be loaded."""
        graph = load_graph(path)
        self.replace(graph, path)

    def save(self, path: str | Path | None = None) -> Path:
        """Save atomically to ``path`` (or the current file); marks clean."""
        target = Path(path) if path else self.path
        if target is None:
            raise ValueError("save: no file name")
        save_graph(self.graph, target)
        self.path = target.resolve()
        self._forced_dirty = False
        self.undo_stack.setClean()
        self.path_changed.emit()
        self.modified_changed.emit(False)
        return self.path

    def snapshot_text(self) -> str:
        """The current graph as graph-file JSON (autosave, comparisons)."""
        return dumps_graph(self.graph)

    def copy_graph(self) -> Graph:
        """A deep copy of the graph for the evaluation worker, made here on the
        GUI thread (the worker never touches the live graph)."""
        return self.graph.copy()
