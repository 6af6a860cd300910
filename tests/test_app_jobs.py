"""The Dataset and Training tabs run the CLI in a separate process: start and
cancel a tiny dataset job (or see the CLI's "not built" message in the tab),
and the parsers of progress and loss lines."""
from __future__ import annotations

import pytest

from test_app_support import boxes, generic_graph, make_window, state_dir, window  # noqa: F401

from app.jobs import EXIT_NOT_BUILT, format_eta, parse_loss, parse_progress
from app.training_tab import read_loss_log


def test_progress_and_loss_parsing():
    assert parse_progress("scenes:  45%|████▌     | 9/20 [00:12<00:15,  1.30scene/s]") == (9, 20)
    assert parse_progress("epoch 2 step 30/100 loss=0.5") == (30, 100)
    assert parse_progress("no counter here") is None
    assert parse_progress("resolution 1280/720 is not a counter") is None  # done > total
    assert parse_loss("step 30/100 loss=0.0123") == pytest.approx(0.0123)
    assert parse_loss("Loss: 1.5e-3") == pytest.approx(1.5e-3)
    assert format_eta(3725) == "1:02:05" and format_eta(65) == "1:05" and format_eta(None) == "—"


def test_loss_log_csv(tmp_path):
    (tmp_path / "log.csv").write_text("step,loss,lr\n1,0.5,1e-4\n2,0.25,1e-4\n3,bad,1e-4\n4,0.125,1e-4\n")
    assert read_loss_log(tmp_path) == [0.5, 0.25, 0.125]
    assert read_loss_log(tmp_path / "missing") == []


@pytest.mark.gui
@pytest.mark.slow
def test_dataset_job_starts_and_cancels(window, qtbot, tmp_path):
    tab = window.dataset_tab
    window.dataset_dock.raise_()
    tab.count.setValue(200)
    tab.res.setValue(16)
    tab.spp.setValue(1)
    tab.workers.setValue(1)
    out = tmp_path / "ds"
    tab.out.setText(str(out))
    assert tab.arguments()[:3] == ["datagen", "--count", "200"]
    with qtbot.waitSignal(tab.job.finished, timeout=90000) as blocker:
        tab.start()
        assert not tab.start_button.isEnabled() and tab.cancel_button.isEnabled()
        # a real generator: wait for its first finished scene in the live grid, then cancel;
        # a missing one exits 3 by itself
        qtbot.waitUntil(lambda: (tab.grid.count() >= 1 and tab.progress.value() >= 1) or not tab.job.running(),
                        timeout=60000)
        if tab.job.running():
            assert "ETA" in tab.status.text() and "scenes/min" in tab.status.text()
            tab.cancel()
    code, message = blocker.args
    assert tab.start_button.isEnabled() and not tab.cancel_button.isEnabled()
    assert not tab.job.running()
    if code == EXIT_NOT_BUILT:
        assert tab.banner.isVisibleTo(tab) and "not built" in tab.banner.text()
        return
    assert message == "cancelled" and "cancelled" in tab.status.text()
    scenes = sorted(p for p in out.rglob("*.exr") if not p.name.startswith("."))
    assert 1 <= len(scenes) < 200
    assert tab.grid.count() == len(scenes)
    assert tab.grid.item(0).icon().availableSizes()


@pytest.mark.gui
def test_training_tab_reports_not_built_or_runs(window, qtbot, tmp_path):
    tab = window.training_tab
    tab.data.setText(str(tmp_path / "no-dataset"))
    tab.run_dir.setText(str(tmp_path / "run"))
    with qtbot.waitSignal(tab.job.finished, timeout=60000) as blocker:
        tab.start()
        qtbot.wait(1500)
        if tab.job.running():
            tab.stop()
    code, message = blocker.args
    assert tab.start_button.isEnabled()
    assert code != 0 or message == "cancelled"  # no dataset there: not built (3), a clear failure, or stopped
    assert tab.banner.isVisibleTo(tab) or "stopped" in tab.status.text()
    if code == EXIT_NOT_BUILT:
        assert "not built" in tab.banner.text()


@pytest.mark.gui
def test_training_tab_arguments_parse_as_the_cli_does(window):
    from app.cli import _parser as build_parser
    tab = window.training_tab
    tab.data.setText("/d")
    tab.run_dir.setText("/r")
    tab.stage.setCurrentText("e2e")
    tab.freeze["light"].setChecked(True)
    tab.freeze["shadow"].setChecked(True)
    tab.real_crops.setValue(4)
    args = build_parser().parse_args(tab.arguments())
    assert (args.data, args.stage, args.out, list(args.freeze), args.real_crops) == ("/d", "e2e", "/r",
                                                                                    ["light", "shadow"], 4)
    for box in tab.freeze.values():
        box.setChecked(False)
    tab.real_crops.setValue(0)
    args = build_parser().parse_args(tab.arguments())
    assert (list(args.freeze), args.real_crops) == ([], 0)


@pytest.mark.gui
def test_loss_curve_follows_the_output(window):
    tab = window.training_tab
    for v in (1.0, 0.5, 0.25):
        tab.job.loss.emit(v)
    assert tab.plot.values == [1.0, 0.5, 0.25]
    shot = tab.plot.grab().toImage()
    assert shot.width() > 0


@pytest.mark.gui
def test_swap_models_needs_onnx_files(window, boxes, tmp_path):
    assert not window.swap_models(str(tmp_path))
    assert any("no .onnx files" in t for t in boxes.texts("critical"))
    assert window.doc.undo_stack.count() == 0


@pytest.mark.gui
def test_swap_models_refuses_a_corrupt_model_and_uses_a_good_one(make_window, boxes, tmp_path):
    import onnx
    from onnx import TensorProto, helper
    from app.commands import AddNodesCommand, NodeSpec
    w = make_window()
    g = w.doc.graph
    from nodes.registry import get_schema
    schema = get_schema("shadow_net")
    assert w.doc.execute(AddNodesCommand(g, [NodeSpec("shadow", "shadow_net", schema.default_params())]))
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "shadow.onnx").write_bytes(b"not a model")
    assert not w.swap_models(str(folder))
    assert any("shadow.onnx" in t and "ONNX" in t for t in boxes.texts("critical"))
    assert g.nodes["shadow"].params["model"] == schema.default_params()["model"]
    # a valid (tiny identity) ONNX file is accepted and swapped in as one undo step
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    model = helper.make_model(helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y]))
    onnx.save(model, str(folder / "shadow.onnx"))
    steps = w.doc.undo_stack.count()
    assert w.swap_models(str(folder))
    assert g.nodes["shadow"].params["model"] == str((folder / "shadow.onnx").resolve())
    assert w.doc.undo_stack.count() == steps + 1
