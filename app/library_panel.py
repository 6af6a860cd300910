"""The object library: the bundled objects, to drag onto the photo (or
double-click to put into the graph's object node)."""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QMimeData, QUrl, Qt, Signal
from PySide6.QtWidgets import QAbstractItemView, QLabel, QListWidget, QListWidgetItem, QVBoxLayout, QWidget

from resources import RESOURCES_DIR

from .scene import OBJECT_SUFFIXES


def bundled_objects() -> list[Path]:
    folder = RESOURCES_DIR / "objects"
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in OBJECT_SUFFIXES) if folder.is_dir() else []


class _DragList(QListWidget):
    def mimeData(self, items) -> QMimeData:  # noqa: N802
        data = QMimeData()
        data.setUrls([QUrl.fromLocalFile(i.data(Qt.ItemDataRole.UserRole)) for i in items])
        return data


class LibraryPanel(QWidget):
    """Signal ``object_chosen(str)``: a double-clicked object file."""

    object_chosen = Signal(str)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.list = _DragList()
        self.list.setDragEnabled(True)
        self.list.setDragDropMode(QAbstractItemView.DragDropMode.DragOnly)
        for path in bundled_objects():
            item = QListWidgetItem(f"◼  {path.stem}")
            item.setData(Qt.ItemDataRole.UserRole, str(path))
            item.setToolTip(f"{path}\nDrag onto the photo to place it; double-click to use it.")
            self.list.addItem(item)
        self.list.itemDoubleClicked.connect(lambda i: self.object_chosen.emit(i.data(Qt.ItemDataRole.UserRole)))
        hint = QLabel("Drag an object onto the photo.")
        hint.setObjectName("dim")
        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        layout.addWidget(hint)
        layout.addWidget(self.list, 1)
