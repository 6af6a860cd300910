"""The searchable add-node menu (Tab or Shift+A, as in Nuke and Blender):
type a few letters of a node's title, type id or category, Enter adds it."""
from __future__ import annotations

from typing import Callable

from PySide6.QtCore import QEvent, QPoint, Qt
from PySide6.QtWidgets import QFrame, QLabel, QLineEdit, QListWidget, QListWidgetItem, QVBoxLayout

from nodes.registry import all_schemas, origin


def matches(query: str, schema) -> bool:
    """Every word of ``query`` appears in the title, type id, category or description."""
    hay = f"{schema.title} {schema.type_id} {schema.category} {schema.description}".lower()
    return all(word in hay for word in query.lower().split())


class AddNodePopup(QFrame):
    """A popup list of node types with a filter line."""

    def __init__(self, parent, on_chosen: Callable[[str], None]) -> None:
        super().__init__(parent, Qt.WindowType.Popup)
        self.setObjectName("addNodePopup")
        self.setStyleSheet("#addNodePopup { background: #2b2b2b; border: 1px solid #f28f1c; }")
        self._on_chosen = on_chosen
        layout = QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)
        layout.setSpacing(4)
        title = QLabel("Add node")
        title.setObjectName("dim")
        self.search = QLineEdit()
        self.search.setPlaceholderText("search nodes…")
        self.list = QListWidget()
        self.list.setMinimumSize(300, 280)
        layout.addWidget(title)
        layout.addWidget(self.search)
        layout.addWidget(self.list)
        self.search.textChanged.connect(self._filter)
        self.search.installEventFilter(self)
        self.list.itemActivated.connect(self._activate)
        self.list.itemClicked.connect(self._activate)
        self._filter("")

    def _filter(self, text: str) -> None:
        self.list.clear()
        for schema in all_schemas():
            if matches(text, schema):
                item = QListWidgetItem(f"{schema.title}    ·  {schema.category}")
                item.setData(Qt.ItemDataRole.UserRole, schema.type_id)
                where = origin(schema.type_id)
                plugin = f" (plugin: {where})" if where not in ("builtin", "") else ""
                item.setToolTip(f"{schema.type_id}{plugin}: {schema.description}")
                self.list.addItem(item)
        if self.list.count():
            self.list.setCurrentRow(0)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802
        if obj is self.search and event.type() == QEvent.Type.KeyPress:
            key = event.key()
            if key in (Qt.Key.Key_Down, Qt.Key.Key_Up):
                row = self.list.currentRow() + (1 if key == Qt.Key.Key_Down else -1)
                self.list.setCurrentRow(max(0, min(self.list.count() - 1, row)))
                return True
            if key in (Qt.Key.Key_Return, Qt.Key.Key_Enter):
                item = self.list.currentItem()
                if item is not None:
                    self._activate(item)
                return True
            if key == Qt.Key.Key_Escape:
                self.close()
                return True
        return super().eventFilter(obj, event)

    def _activate(self, item: QListWidgetItem) -> None:
        type_id = item.data(Qt.ItemDataRole.UserRole)
        self.close()
        self._on_chosen(type_id)

    def popup(self, global_pos: QPoint) -> None:
        self.search.clear()
        self._filter("")
        self.move(global_pos)
        self.show()
        self.search.setFocus()
