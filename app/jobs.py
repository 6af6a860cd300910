"""Long jobs (dataset generation, training, export) as separate processes.

A :class:`CliJob` runs ``python -m app.cli <subcommand> ...`` in a
``QProcess``: the GUI stays responsive and a crash there cannot take the app
down.  Its output is parsed for a tqdm-style ``done/total`` counter and for
``loss`` values.  Exit status 3 is the CLI's "not built yet": the job then
reports the CLI's own message rather than failing.

Long work inside a node run in the app's own evaluation (an object's PRT
precomputation, :class:`nodes.events.NodeProgress`) shows in the status bar
instead: :class:`NodeProgressRelay` brings its events to the GUI thread and
:class:`NodeProgressStrip` shows them with a Cancel button.
"""
from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path

from PySide6.QtCore import QObject, QProcess, QProcessEnvironment, QTimer, Signal
from PySide6.QtWidgets import QWidget

EXIT_NOT_BUILT = 3
ROOT = Path(__file__).resolve().parents[1]
_COUNTER = re.compile(r"(?<![\d.])(\d+)\s*/\s*(\d+)(?![\d.])")
_LOSS = re.compile(r"\bloss\b\s*[=:]?\s*([-+]?\d*\.?\d+(?:[eE][-+]?\d+)?)", re.IGNORECASE)


def parse_progress(line: str) -> tuple[int, int] | None:
    """The last ``done/total`` counter in a progress line (tqdm's ``12/100``)."""
    found = _COUNTER.findall(line)
    for done, total in reversed(found):
        d, t = int(done), int(total)
        if 0 <= d <= t and t > 0:
            return d, t
    return None


def parse_loss(line: str) -> float | None:
    """A ``loss=0.0123`` (or ``loss: 0.0123``) value in an output line."""
    m = _LOSS.search(line)
    return float(m.group(1)) if m else None


def format_eta(seconds: float) -> str:
    if not seconds or seconds != seconds or seconds < 0 or seconds > 1e7:
        return "—"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class CliJob(QObject):
    """One run of a ``neucomp`` subcommand.

    Signals: ``line(str)`` for each output line, ``progress(int, int)``,
    ``loss(float)``, ``finished(int, str)`` with the exit code and a message
    (the CLI's "not built" explanation for exit 3, the last output lines for
    a failure, empty on success or cancel).
    """

    line = Signal(str)
    progress = Signal(int, int)
    loss = Signal(float)
    finished = Signal(int, str)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.process: QProcess | None = None
        self.lines: list[str] = []
        self.started_at = 0.0
        self.cancelled = False
        self.done_total: tuple[int, int] | None = None
        self._buffer = ""
        self._kill_timer = QTimer(self)
        self._kill_timer.setSingleShot(True)
        self._kill_timer.timeout.connect(self._kill)

    def running(self) -> bool:
        return self.process is not None and self.process.state() != QProcess.ProcessState.NotRunning

    def start(self, args: list[str]) -> None:
        """Start ``neucomp <args>`` (refuses while one is running)."""
        if self.running():
            raise RuntimeError("a job is already running")
        self.lines, self._buffer, self.cancelled, self.done_total = [], "", False, None
        proc = QProcess(self)
        proc.setProcessChannelMode(QProcess.ProcessChannelMode.MergedChannels)
        env = QProcessEnvironment.systemEnvironment()
        env.insert("PYTHONUNBUFFERED", "1")
        env.insert("PYTHONPATH", str(ROOT) + os.pathsep + env.value("PYTHONPATH", ""))
        proc.setProcessEnvironment(env)
        proc.setWorkingDirectory(str(ROOT))
        proc.readyReadStandardOutput.connect(self._read)
        proc.finished.connect(self._finished)
        proc.errorOccurred.connect(self._error)
        self.process = proc
        self.started_at = time.monotonic()
        self.line.emit("$ neucomp " + " ".join(args))
        proc.start(sys.executable, ["-m", "app.cli", *args])

    def cancel(self) -> None:
        """Ask the process to stop (SIGTERM), killing it after 5 s."""
        if self.running():
            self.cancelled = True
            self.process.terminate()
            self._kill_timer.start(5000)

    def _kill(self) -> None:
        if self.running():
            self.process.kill()

    def wait(self, ms: int = 10000) -> bool:
        return self.process is None or self.process.waitForFinished(ms)

    def _read(self) -> None:
        data = bytes(self.process.readAllStandardOutput()).decode("utf-8", "replace")
        self._buffer += data
        parts = re.split(r"[\r\n]", self._buffer)
        self._buffer = parts.pop()
        for text in parts:
            self._handle(text)

    def _handle(self, text: str) -> None:
        text = text.rstrip()
        if not text:
            return
        self.lines.append(text)
        del self.lines[:-400]
        self.line.emit(text)
        counter = parse_progress(text)
        if counter is not None:
            self.done_total = counter
            self.progress.emit(*counter)
        value = parse_loss(text)
        if value is not None:
            self.loss.emit(value)

    def _finished(self, code: int, status) -> None:
        self._kill_timer.stop()
        if self._buffer:
            self._handle(self._buffer)
            self._buffer = ""
        if self.cancelled:
            message = "cancelled"
        elif code == EXIT_NOT_BUILT:
            message = "\n".join(self.lines[-3:]) or "this part of Neucomp is not built yet"
        elif code != 0:
            message = "\n".join(self.lines[-6:]) or f"exited with status {code}"
        else:
            message = ""
        self.finished.emit(int(code), message)

    def _error(self, error) -> None:
        if error == QProcess.ProcessError.FailedToStart:
            self.line.emit(f"could not start {sys.executable}")
            self.finished.emit(-1, f"could not start {sys.executable} -m app.cli")

    def eta_seconds(self) -> float | None:
        """Seconds left from the progress counter and the time so far."""
        if not self.done_total or self.done_total[0] <= 0:
            return None
        done, total = self.done_total
        elapsed = time.monotonic() - self.started_at
        return elapsed * (total - done) / done


# ------------------------------------------------------- work inside a node run
class NodeProgressRelay(QObject):
    """Hands :data:`nodes.events.progress_events` (sent from the evaluation
    thread) to the GUI thread: ``progress(GraphEvent)`` is emitted for each
    ``node_progress`` event and delivered, queued, to receivers living on the
    GUI thread.  :meth:`close` stops listening."""

    progress = Signal(object)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        from nodes.events import progress_events
        self._off = progress_events.subscribe(self._on_event)

    def _on_event(self, event) -> None:
        if event.kind == "node_progress":
            self.progress.emit(event)

    def close(self) -> None:
        if self._off is not None:
            self._off()
            self._off = None


class NodeProgressStrip(QWidget):
    """Status bar strip for long work inside a node run (an object's PRT
    precomputation): what, a percentage bar with the time left, and Cancel.

    Hidden until a ``node_progress`` event arrives, hidden again on the
    work's ``done`` event.  Cancel calls the event's ``cancel``: the work
    stops at its next progress report and the evaluation ends with one
    "... cancelled" line (shown by the window's status bar, no dialog).
    """

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        from PySide6.QtWidgets import QHBoxLayout, QLabel, QProgressBar, QPushButton
        self.setObjectName("nodeProgress")
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        self.label = QLabel("")
        self.bar = QProgressBar()
        self.bar.setRange(0, 1000)
        self.bar.setMaximumWidth(180)
        self.bar.setTextVisible(True)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("stop this precomputation (it runs again on the next evaluation)")
        self.cancel_button.clicked.connect(self.cancel)
        for w in (self.label, self.bar, self.cancel_button):
            lay.addWidget(w)
        self.node_id: str | None = None
        self._cancel = None
        self._started = 0.0
        self._first_fraction = 0.0
        self.hide()

    def show_event(self, event) -> None:
        """Show one ``node_progress`` event (a slot for :class:`NodeProgressRelay`)."""
        d = event.detail
        if d.get("done"):
            if self._cancel is None or d.get("cancel") == self._cancel:
                self.finish()
            return
        if d.get("cancel") != self._cancel:          # new work
            self._cancel = d.get("cancel")
            self._started = time.monotonic()
            self._first_fraction = float(d.get("fraction", 0.0))
            self.cancel_button.setEnabled(True)
            self.cancel_button.setText("Cancel")
        self.node_id = event.node_id
        fraction = float(d.get("fraction", 0.0))
        self.bar.setValue(int(round(1000 * fraction)))
        self.bar.setFormat(f"{100 * fraction:.0f} %  {format_eta(self.eta_seconds(fraction))} left")
        self.label.setText(f"{event.node_id}: {d.get('what', '')}")
        self.label.setToolTip(d.get("stage", ""))
        self.bar.setToolTip(d.get("stage", ""))
        self.show()

    def eta_seconds(self, fraction: float) -> float | None:
        done = fraction - self._first_fraction
        if done <= 0.02:
            return None
        return (time.monotonic() - self._started) * (1.0 - fraction) / done

    def cancel(self) -> None:
        """Ask the running work to stop."""
        if self._cancel is not None:
            self._cancel()
            self.cancel_button.setEnabled(False)
            self.cancel_button.setText("Cancelling…")

    def finish(self) -> None:
        self._cancel = None
        self.node_id = None
        self.hide()
