"""Autosave at an interval and before crash-prone operations, recovery after
a crash, and closing with unsaved changes."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from test_app_support import boxes, make_window, state_dir, wait, window, generic_graph  # noqa: F401

from PySide6.QtWidgets import QMessageBox

from app.autosave import autosave_dir, find_recoverable
from app.commands import SetParamsCommand
from nodes.graph_file import dumps_graph, graph_from_dict

pytestmark = [pytest.mark.gui]


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_autosave_writes_the_session_before_risky_operations(window):
    saver = window.autosaver
    assert not saver.save_now("interval")          # nothing unsaved: nothing written
    assert not saver.path.exists()
    window.doc.execute(SetParamsCommand(window.doc.graph, "blend", {"reflection_gain": 0.5}))
    window.autosave_now("open photo")
    data = json.loads(saver.path.read_text())
    assert data["pid"] == os.getpid() and data["reason"] == "open photo"
    assert dumps_graph(graph_from_dict(data["graph"])) == dumps_graph(window.doc.graph)
    # its own live session is not offered for recovery
    assert find_recoverable() == []
    # the interval timer writes too
    saver.path.unlink()
    saver.timer.setInterval(50)
    saver.timer.start()
    from PySide6.QtTest import QTest
    for _ in range(40):
        QTest.qWait(25)
        if saver.path.exists():
            break
    assert saver.path.exists() and saver.last_reason == "interval"
    # undoing back to the saved state removes it: nothing left to recover
    window.doc.undo_stack.undo()
    assert not saver.path.exists()


def test_recovery_after_a_crash(make_window, boxes):
    w = make_window()
    w.doc.execute(SetParamsCommand(w.doc.graph, "blend", {"shadow_gain": 3.0}))
    w.autosave_now("test")
    crashed = json.loads(w.autosaver.path.read_text())
    expected = dumps_graph(w.doc.graph)
    # pretend that process died: the file stays, its pid is gone
    crashed["pid"] = _dead_pid()
    stale = autosave_dir() / "session-crashed.json"
    stale.write_text(json.dumps(crashed))
    entries = find_recoverable()
    assert [e["file"] for e in entries] == [str(stale)]
    # the start-up offer, answered "Yes"
    from app.main import _offer_recovery
    boxes.answer = QMessageBox.StandardButton.Yes
    w2 = make_window(demo=False)
    assert _offer_recovery(w2)
    assert any("did not close properly" in t for t in boxes.texts("question"))
    assert dumps_graph(w2.doc.graph) == expected
    assert w2.doc.is_modified()
    assert not stale.exists()
    wait(w2)
    # refusing the offer discards it
    stale.write_text(json.dumps(crashed))
    boxes.answer = QMessageBox.StandardButton.No
    w3 = make_window(demo=False)
    assert not _offer_recovery(w3)
    assert not stale.exists()


def test_closing_with_unsaved_changes_asks(make_window, boxes, tmp_path):
    w = make_window()
    w.doc.execute(SetParamsCommand(w.doc.graph, "blend", {"shadow_gain": 2.0}))
    boxes.answer = QMessageBox.StandardButton.Cancel
    assert not w.close()
    assert w.isVisible()
    assert any("Save the changes" in t for t in boxes.texts("question"))
    boxes.answer = QMessageBox.StandardButton.Discard
    assert w.close()
    assert not w.autosaver.path.exists()
