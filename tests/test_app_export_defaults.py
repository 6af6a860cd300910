"""The Training tab's ONNX export defaults to a user folder, never the shipped
models' folder, and replaces the shipped models only with its explicit box
(the CLI's --overwrite-shipped); the Properties panel shows a parameter's unit."""
from __future__ import annotations

import pytest

from test_app_support import boxes, generic_graph, make_window, state_dir, window  # noqa: F401

from resources import SHIPPED_MODELS_DIR, is_shipped


@pytest.mark.gui
def test_export_defaults_to_a_user_folder_and_needs_the_box_for_the_shipped_one(window, tmp_path):
    from app.cli import _parser
    tab = window.training_tab
    assert not is_shipped(tab.models_dir.text())
    assert not tab.overwrite_shipped.isChecked()
    tab.run_dir.setText(str(tmp_path / "run"))
    args = _parser().parse_args(tab.export_arguments())
    assert args.out == tab.models_dir.text() and not args.overwrite_shipped
    tab.models_dir.setText(str(SHIPPED_MODELS_DIR))
    assert "--overwrite-shipped" not in tab.export_arguments()      # the CLI refuses it then
    tab.overwrite_shipped.setChecked(True)
    args = _parser().parse_args(tab.export_arguments())
    assert args.overwrite_shipped and args.out == str(SHIPPED_MODELS_DIR)


@pytest.mark.gui
def test_properties_show_the_unit_as_a_spin_box_suffix(window):
    from PySide6.QtWidgets import QDoubleSpinBox
    from app.commands import AddNodesCommand, NodeSpec
    from nodes.registry import get_schema
    g = window.doc.graph
    blend = next((i for i, n in g.nodes.items() if n.type == "blend"), None)
    if blend is None:
        assert window.doc.execute(AddNodesCommand(g, [NodeSpec("b", "blend", get_schema("blend").default_params())]))
        blend = "b"
    window.props.show_node(blend)
    spins = window.props.findChildren(QDoubleSpinBox)
    assert spins and all(s.suffix() == " ×" for s in spins[:2])
