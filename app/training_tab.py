"""The Training tab: pick a dataset and a stage, start and stop
``neucomp train``, watch the loss curve, export to ONNX with
``neucomp export`` and swap the new models into the open graph."""
from __future__ import annotations

import csv
import time
from pathlib import Path

from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFormLayout, QGroupBox, QHBoxLayout, QLabel,
                               QLineEdit, QPlainTextEdit, QProgressBar, QPushButton, QSpinBox, QVBoxLayout,
                               QWidget)

from nets.layout import NET_NAMES
from resources import is_shipped

from .dataset_tab import _folder_row, start_stop_row
from .jobs import EXIT_NOT_BUILT, CliJob, format_eta
from .loss_plot import LossPlot


def user_models_dir() -> Path:
    """The Export box's default folder: ``$NEUCOMP_CACHE_DIR/models`` or
    ``~/.cache/neucomp/models`` (never the shipped models' folder)."""
    import os
    root = os.environ.get("NEUCOMP_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "neucomp")
    return Path(root) / "models"

STAGES = ("light", "shadow", "reflection", "mask", "e2e", "all")


def read_loss_log(run_dir: Path) -> list[float]:
    """Loss values from the CSV log of a run (the first column named like
    ``loss`` or ``train_loss``), [] when there is none."""
    for path in sorted(run_dir.glob("*.csv")):
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
        except (OSError, csv.Error, UnicodeDecodeError):
            continue
        if not rows:
            continue
        column = next((c for c in rows[0] if c and c.strip().lower() in ("loss", "train_loss")), None)
        if column is None:
            continue
        out = []
        for r in rows:
            try:
                out.append(float(r[column]))
            except (TypeError, ValueError):
                pass
        return out
    return []


class TrainingTab(QWidget):
    """Signals ``about_to_start`` (autosave first) and ``swap_models(str)``:
    the folder of exported ONNX files to put into the graph."""

    about_to_start = Signal()
    swap_models = Signal(str)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.job = CliJob(self)
        self.job.line.connect(self._line)
        self.job.progress.connect(self._progress)
        self.job.loss.connect(self._loss)
        self.job.finished.connect(self._finished)
        self.export_job = CliJob(self)
        self.export_job.line.connect(self._line)
        self.export_job.finished.connect(self._export_finished)
        self.data = QLineEdit(str(Path.cwd() / "out" / "dataset"))
        self.stage = QComboBox()
        self.stage.addItems(STAGES)
        self.run_dir = QLineEdit(str(Path.cwd() / "out" / "run"))
        self.device = QComboBox()
        self.device.addItems(["cpu", "cuda"])
        self.resume = QCheckBox("resume the run in this folder")
        self.freeze = {n: QCheckBox(n) for n in NET_NAMES}
        for n, box_ in self.freeze.items():
            box_.setToolTip(f"keep the {n} network's weights fixed in every stage")
        freeze_row = QHBoxLayout()
        for box_ in self.freeze.values():
            freeze_row.addWidget(box_)
        freeze_row.addStretch(1)
        self.real_crops = QSpinBox()
        self.real_crops.setRange(0, 64)
        self.real_crops.setToolTip("crops of the dataset's real training panoramas added to every light-stage batch")
        box = QGroupBox("neucomp train")
        form = QFormLayout(box)
        form.addRow("dataset (--data)", _folder_row(self.data, "Dataset folder", self))
        form.addRow("stage (--stage)", self.stage)
        form.addRow("run folder (--out)", _folder_row(self.run_dir, "Run folder", self))
        form.addRow("device (--device)", self.device)
        form.addRow("keep fixed (--freeze)", freeze_row)
        form.addRow("real crops per light batch (--real-crops)", self.real_crops)
        form.addRow("", self.resume)
        self.start_button, self.stop_button, row = start_stop_row("Start training", self.start, "Stop", self.stop)
        self.models_dir = QLineEdit(str(user_models_dir()))
        self.overwrite_shipped = QCheckBox("replace the shipped models (--overwrite-shipped)")
        self.overwrite_shipped.setToolTip("Without it, export refuses a folder inside Neucomp's shipped "
                                          "resources (the bundled networks are never overwritten by mistake)")
        export_box = QGroupBox("Export and use")
        ef = QFormLayout(export_box)
        ef.addRow("ONNX folder (--out)", _folder_row(self.models_dir, "Models folder", self))
        ef.addRow("", self.overwrite_shipped)
        self.export_button = QPushButton("Export to ONNX")
        self.swap_button = QPushButton("Use these models in the graph")
        self.export_button.clicked.connect(self.export)
        self.swap_button.clicked.connect(lambda: self.swap_models.emit(self.models_dir.text().strip()))
        er = QHBoxLayout()
        er.addWidget(self.export_button)
        er.addWidget(self.swap_button)
        er.addStretch(1)
        ef.addRow(er)
        self.banner = QLabel()
        self.banner.setObjectName("banner")
        self.banner.setWordWrap(True)
        self.banner.hide()
        self.progress = QProgressBar()
        self.status = QLabel("idle")
        self.status.setObjectName("dim")
        self.plot = LossPlot()
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(2000)
        self.log.setPlaceholderText("the trainer's output appears here")
        left = QVBoxLayout()
        left.addWidget(box)
        left.addLayout(row)
        left.addWidget(export_box)
        left.addWidget(self.banner)
        left.addWidget(self.progress)
        left.addWidget(self.status)
        left.addStretch(1)
        right = QVBoxLayout()
        title = QLabel("Loss")
        title.setObjectName("heading")
        right.addWidget(title)
        right.addWidget(self.plot, 2)
        right.addWidget(self.log, 1)
        layout = QHBoxLayout(self)
        layout.addLayout(left, 2)
        layout.addLayout(right, 3)
        self._poll = QTimer(self)
        self._poll.setInterval(2000)
        self._poll.timeout.connect(self._poll_log)

    def arguments(self) -> list[str]:
        args = ["train", "--data", self.data.text().strip(), "--stage", self.stage.currentText(),
                "--out", self.run_dir.text().strip(), "--device", self.device.currentText()]
        frozen = [n for n, box in self.freeze.items() if box.isChecked()]
        if frozen:
            args += ["--freeze", *frozen]
        if self.real_crops.value():
            args += ["--real-crops", str(self.real_crops.value())]
        if self.resume.isChecked():
            args.append("--resume")
        return args

    def start(self) -> None:
        if self.job.running():
            return
        self.about_to_start.emit()
        self.banner.hide()
        self.plot.clear()
        self.log.clear()
        self.progress.setRange(0, 0)
        self.status.setText("starting…")
        self.start_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        self.job.start(self.arguments())
        self._poll.start()

    def stop(self) -> None:
        self.status.setText("stopping…")
        self.job.cancel()

    def export(self) -> None:
        if self.export_job.running():
            return
        self.about_to_start.emit()
        self.banner.hide()
        self.status.setText("exporting…")
        self.export_button.setEnabled(False)
        self.export_job.start(self.export_arguments())

    def _line(self, text: str) -> None:
        self.log.appendPlainText(text)

    def _progress(self, done: int, total: int) -> None:
        self.progress.setRange(0, total)
        self.progress.setValue(done)
        self.status.setText(f"step {done} / {total} · ETA {format_eta(self.job.eta_seconds())}")

    def _loss(self, value: float) -> None:
        if not read_loss_log(Path(self.run_dir.text().strip())):
            self.plot.add(value)

    def _poll_log(self) -> None:
        values = read_loss_log(Path(self.run_dir.text().strip()))
        if values:
            self.plot.set_values(values)

    def _finished(self, code: int, message: str) -> None:
        self._poll.stop()
        self._poll_log()
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if code == 0 else 0)
        self.start_button.setEnabled(True)
        self.stop_button.setEnabled(False)
        if code == EXIT_NOT_BUILT:
            self.status.setText("not built")
            self.banner.setText("Training is not built in this version of Neucomp.\n" + message)
            self.banner.show()
        elif message == "cancelled":
            self.status.setText("stopped — tick 'resume' to continue from the last checkpoint")
        elif code != 0:
            self.status.setText(f"failed (exit status {code})")
            self.banner.setText(message)
            self.banner.show()
        else:
            self.status.setText(f"finished at {time.strftime('%H:%M:%S')}")

    def export_arguments(self) -> list[str]:
        """The ``neucomp export`` arguments the Export button runs."""
        out = self.models_dir.text().strip()
        args = ["export", self.run_dir.text().strip(), "--out", out]
        if self.overwrite_shipped.isChecked() and is_shipped(out):
            args.append("--overwrite-shipped")
        return args

    def _export_finished(self, code: int, message: str) -> None:
        self.export_button.setEnabled(True)
        if code != 0:
            self.status.setText(f"export failed (exit status {code})")
            self.banner.setText(message)
            self.banner.show()
        else:
            self.status.setText("exported — 'Use these models in the graph' swaps them in")
