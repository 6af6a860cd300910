"""The Dataset tab: the ``neucomp datagen`` settings as a form, start and
cancel, a progress bar with ETA and a live grid of the finished scenes
(thumbnails of each scene EXR's composite ``I``, else its background ``B``)."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSize, Qt, QTimer, Signal
from PySide6.QtGui import QIcon, QImage, QPixmap
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QFormLayout, QGroupBox, QHBoxLayout, QLabel, QLineEdit,
                               QListView, QListWidget, QListWidgetItem, QPlainTextEdit, QProgressBar, QPushButton,
                               QSpinBox, QVBoxLayout, QWidget)

from .display import layer_array, thumbnail
from .jobs import EXIT_NOT_BUILT, CliJob, format_eta

GRID_LIMIT = 64
THUMB = 96


def start_stop_row(start_text: str, on_start, stop_text: str, on_stop) -> tuple[QPushButton, QPushButton, QHBoxLayout]:
    """A job's Start (primary) and Stop/Cancel buttons in a row; Stop starts disabled."""
    start, stop = QPushButton(start_text), QPushButton(stop_text)
    start.setObjectName("primary")
    stop.setEnabled(False)
    start.clicked.connect(on_start)
    stop.clicked.connect(on_stop)
    row = QHBoxLayout()
    row.addWidget(start)
    row.addWidget(stop)
    row.addStretch(1)
    return start, stop, row


def _folder_row(edit: QLineEdit, title: str, parent: QWidget) -> QWidget:
    w = QWidget()
    row = QHBoxLayout(w)
    row.setContentsMargins(0, 0, 0, 0)
    row.addWidget(edit, 1)
    b = QPushButton("…")
    b.setFixedWidth(28)
    b.setStyleSheet("padding: 2px;")
    b.clicked.connect(lambda: edit.setText(QFileDialog.getExistingDirectory(parent, title, edit.text()) or edit.text()))
    row.addWidget(b)
    return w


def scene_thumbnail(path: Path) -> np.ndarray | None:
    """A thumbnail of one dataset scene (its ``I`` layer, else ``B``, else the first)."""
    from renderer.layer_stack import read_layer_stack
    stack = read_layer_stack(path).layers
    for name in ("I", "B"):
        if name in stack:
            return thumbnail(layer_array(stack[name]), THUMB)
    a = layer_array(stack)
    return None if a is None else thumbnail(a, THUMB)


class DatasetTab(QWidget):
    """Signal ``about_to_start`` lets the window autosave first."""

    about_to_start = Signal()

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.job = CliJob(self)
        self.job.line.connect(self._line)
        self.job.progress.connect(self._progress)
        self.job.finished.connect(self._finished)
        self.count = QSpinBox()
        self.count.setRange(1, 10_000_000)
        self.count.setValue(100)
        self.res = QSpinBox()
        self.res.setRange(8, 4096)
        self.res.setValue(128)
        self.spp = QSpinBox()
        self.spp.setRange(1, 1_000_000)
        self.spp.setValue(512)
        self.seed = QSpinBox()
        self.seed.setRange(0, 2**31 - 1)
        self.workers = QSpinBox()
        self.workers.setRange(1, 256)
        self.workers.setValue(2)
        self.out = QLineEdit(str(Path.cwd() / "out" / "dataset"))
        self.hdri = QLineEdit()
        self.hdri.setPlaceholderText("optional: folders of HDR panoramas, separated by ;")
        self.resume = QCheckBox("resume an interrupted dataset in this folder")
        form_box = QGroupBox("neucomp datagen")
        form = QFormLayout(form_box)
        form.addRow("scenes (--count)", self.count)
        form.addRow("resolution px (--res)", self.res)
        form.addRow("samples per pixel (--spp)", self.spp)
        form.addRow("seed (--seed)", self.seed)
        form.addRow("worker processes (--workers)", self.workers)
        form.addRow("output folder (--out)", _folder_row(self.out, "Dataset folder", self))
        form.addRow("panoramas (--hdri)", self.hdri)
        form.addRow("", self.resume)
        self.start_button, self.cancel_button, buttons = start_stop_row("Start", self.start, "Cancel", self.cancel)
        self.progress = QProgressBar()
        self.progress.setFormat("%v / %m scenes")
        self.status = QLabel("idle")
        self.status.setObjectName("dim")
        self.banner = QLabel()
        self.banner.setObjectName("banner")
        self.banner.setWordWrap(True)
        self.banner.hide()
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(2000)
        self.log.setPlaceholderText("the generator's output appears here")
        self.grid = QListWidget()
        self.grid.setViewMode(QListView.ViewMode.IconMode)
        self.grid.setIconSize(QSize(THUMB, THUMB))
        self.grid.setResizeMode(QListView.ResizeMode.Adjust)
        self.grid.setMovement(QListView.Movement.Static)
        self.grid.setSortingEnabled(True)   # newest scene (highest number) first
        self.grid.sortItems(Qt.SortOrder.DescendingOrder)
        left = QVBoxLayout()
        left.addWidget(form_box)
        left.addLayout(buttons)
        left.addWidget(self.banner)
        left.addWidget(self.progress)
        left.addWidget(self.status)
        left.addWidget(self.log, 1)
        right = QVBoxLayout()
        title = QLabel("Finished scenes")
        title.setObjectName("heading")
        right.addWidget(title)
        right.addWidget(self.grid, 1)
        layout = QHBoxLayout(self)
        layout.addLayout(left, 2)
        layout.addLayout(right, 3)
        self._seen: set[str] = set()
        self._poll = QTimer(self)
        self._poll.setInterval(1000)
        self._poll.timeout.connect(self.poll_scenes)

    def arguments(self) -> list[str]:
        args = ["datagen", "--count", str(self.count.value()), "--res", str(self.res.value()),
                "--spp", str(self.spp.value()), "--seed", str(self.seed.value()),
                "--out", self.out.text().strip(), "--workers", str(self.workers.value())]
        for folder in [h.strip() for h in self.hdri.text().split(";") if h.strip()]:
            args += ["--hdri", folder]
        if self.resume.isChecked():
            args.append("--resume")
        return args

    def start(self) -> None:
        if self.job.running():
            return
        if not self.out.text().strip():
            self._show_banner("Choose an output folder first.")
            return
        self.about_to_start.emit()
        self.banner.hide()
        self.log.clear()
        self.progress.setRange(0, self.count.value())
        self.progress.setValue(0)
        self.status.setText("starting…")
        self.start_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self._seen = set()
        self.grid.clear()
        self.job.start(self.arguments())
        self._poll.start()

    def cancel(self) -> None:
        self.status.setText("cancelling…")
        self.job.cancel()

    def _show_banner(self, text: str) -> None:
        self.banner.setText(text)
        self.banner.show()

    def _line(self, text: str) -> None:
        self.log.appendPlainText(text)

    def _progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, total)
        self.progress.setValue(done)
        elapsed = time.monotonic() - self.job.started_at
        rate = done / elapsed * 60 if elapsed > 0 else 0.0
        self.status.setText(f"{done} / {total} scenes · {rate:.1f} scenes/min · ETA {format_eta(self.job.eta_seconds())}")

    def _finished(self, code: int, message: str) -> None:
        self._poll.stop()
        self.poll_scenes(limit=GRID_LIMIT)
        self.start_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        if code == EXIT_NOT_BUILT:
            self.status.setText("not built")
            self._show_banner("The dataset generator is not built in this version of Neucomp.\n" + message)
        elif message == "cancelled":
            self.status.setText("cancelled — finished scenes are kept; tick 'resume' to continue")
        elif code != 0:
            self.status.setText(f"failed (exit status {code})")
            self._show_banner(message)
        else:
            self.status.setText("finished")

    def poll_scenes(self, limit: int = 2) -> None:
        """Add thumbnails of scenes finished since the last poll (``limit``
        per call, so a big folder never stalls the GUI)."""
        folder = Path(self.out.text().strip())
        if not folder.is_dir():
            return
        fresh = sorted((p for p in folder.rglob("*.exr") if not p.name.startswith(".") and str(p) not in self._seen),
                       key=lambda p: p.stat().st_mtime)
        for path in fresh[:limit]:
            self._seen.add(str(path))
            try:
                thumb = scene_thumbnail(path)
            except Exception:  # noqa: BLE001 - a scene being replaced; shown next time
                self._seen.discard(str(path))
                continue
            if thumb is None:
                continue
            h, w = thumb.shape[:2]
            img = QImage(np.ascontiguousarray(thumb).data, w, h, 3 * w, QImage.Format.Format_RGB888).copy()
            item = QListWidgetItem(QIcon(QPixmap.fromImage(img)), path.stem)
            item.setToolTip(str(path))
            self.grid.addItem(item)
            while self.grid.count() > GRID_LIMIT:
                self.grid.takeItem(self.grid.count() - 1)
