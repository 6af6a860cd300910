"""The dark look of compositing packages (Nuke, Natron): Fusion style, grey
panels, orange accents."""
from __future__ import annotations

from PySide6.QtGui import QColor, QPalette
from PySide6.QtWidgets import QApplication

ACCENT = QColor(242, 143, 28)        # Nuke-like orange
ACCENT_DIM = QColor(170, 100, 20)
WINDOW = QColor(50, 50, 50)
PANEL = QColor(42, 42, 42)
BASE = QColor(34, 34, 34)
TEXT = QColor(214, 214, 214)
TEXT_DIM = QColor(140, 140, 140)
ERROR = QColor(230, 70, 60)
OK = QColor(110, 200, 120)
OVERRIDE = QColor(255, 170, 40)

#: header colours of node categories in the node editor
CATEGORY_COLOURS = {
    "Input": QColor(72, 110, 72), "Output": QColor(120, 60, 60), "Lighting": QColor(60, 95, 135),
    "Compositing": QColor(100, 75, 130), "Render": QColor(150, 95, 40), "Renderer": QColor(150, 95, 40),
    "Scene": QColor(60, 120, 115), "Networks": QColor(135, 70, 110), "Network": QColor(135, 70, 110),
}


def category_colour(category: str) -> QColor:
    if category in CATEGORY_COLOURS:
        return CATEGORY_COLOURS[category]
    h = sum(ord(c) * (i + 1) for i, c in enumerate(category)) % 360
    return QColor.fromHsv(h, 90, 130)


STYLESHEET = """
QMainWindow, QDialog { background: #323232; }
QWidget { color: #d6d6d6; font-size: 9pt; }
QDockWidget { titlebar-close-icon: none; }
QDockWidget::title { background: #262626; padding: 4px 8px; border-bottom: 1px solid #1a1a1a;
                     text-align: left; font-weight: bold; color: #bdbdbd; }
QTabWidget::pane { border: 1px solid #1e1e1e; top: -1px; }
QTabBar::tab { background: #2a2a2a; color: #a0a0a0; padding: 5px 14px; border: 1px solid #1e1e1e;
               border-bottom: none; margin-right: 1px; }
QTabBar::tab:selected { background: #3a3a3a; color: #f0f0f0; border-top: 2px solid #f28f1c; }
QToolBar { background: #2c2c2c; border: none; spacing: 4px; padding: 2px; }
QToolButton { background: transparent; border: 1px solid transparent; border-radius: 3px; padding: 3px 6px; }
QToolButton:hover { background: #444; border-color: #555; }
QToolButton:checked { background: #5a3f1e; border-color: #f28f1c; }
QPushButton { background: #444; border: 1px solid #2a2a2a; border-radius: 3px; padding: 4px 12px; }
QPushButton:hover { background: #505050; }
QPushButton:pressed { background: #3a3a3a; }
QPushButton:disabled { color: #777; background: #3a3a3a; }
QPushButton#primary { background: #8a5a1c; border-color: #f28f1c; color: #fff; }
QLineEdit, QSpinBox, QDoubleSpinBox, QComboBox, QPlainTextEdit, QTextEdit {
    background: #262626; border: 1px solid #1a1a1a; border-radius: 2px; padding: 2px 4px;
    selection-background-color: #f28f1c; selection-color: #000; }
QLineEdit:focus, QSpinBox:focus, QDoubleSpinBox:focus, QComboBox:focus { border-color: #f28f1c; }
QComboBox QAbstractItemView { background: #262626; selection-background-color: #f28f1c; }
QMenuBar { background: #2a2a2a; border-bottom: 1px solid #1a1a1a; }
QMenuBar::item:selected { background: #444; }
QMenu { background: #2e2e2e; border: 1px solid #1a1a1a; }
QMenu::item { padding: 4px 22px 4px 22px; }
QMenu::item:selected { background: #f28f1c; color: #000; }
QMenu::separator { height: 1px; background: #444; margin: 3px 6px; }
QStatusBar { background: #262626; border-top: 1px solid #1a1a1a; color: #a8a8a8; }
QStatusBar QLabel { padding: 0 6px; }
QProgressBar { background: #262626; border: 1px solid #1a1a1a; border-radius: 2px; text-align: center; }
QProgressBar::chunk { background: #f28f1c; }
QSlider::groove:horizontal { height: 4px; background: #1e1e1e; border-radius: 2px; }
QSlider::handle:horizontal { background: #bdbdbd; width: 10px; margin: -5px 0; border-radius: 5px; }
QSlider::sub-page:horizontal { background: #8a5a1c; border-radius: 2px; }
QScrollBar:vertical { background: #2a2a2a; width: 10px; }
QScrollBar::handle:vertical { background: #4a4a4a; min-height: 20px; border-radius: 4px; }
QScrollBar:horizontal { background: #2a2a2a; height: 10px; }
QScrollBar::handle:horizontal { background: #4a4a4a; min-width: 20px; border-radius: 4px; }
QScrollBar::add-line, QScrollBar::sub-line { width: 0; height: 0; }
QListWidget, QTreeWidget { background: #262626; border: 1px solid #1a1a1a; }
QListWidget::item:selected { background: #5a3f1e; border: 1px solid #f28f1c; }
QGroupBox { border: 1px solid #1e1e1e; border-radius: 3px; margin-top: 12px; padding-top: 6px; }
QGroupBox::title { subcontrol-origin: margin; left: 8px; padding: 0 4px; color: #f28f1c; }
QHeaderView::section { background: #2e2e2e; border: 1px solid #1e1e1e; padding: 3px; }
QToolTip { background: #1e1e1e; color: #e8e8e8; border: 1px solid #f28f1c; padding: 4px; }
QLabel#banner { background: #4a3518; border: 1px solid #f28f1c; border-radius: 3px; padding: 8px; color: #ffd9a8; }
QLabel#heading { font-size: 11pt; font-weight: bold; color: #e8e8e8; }
QLabel#dim { color: #8c8c8c; }
"""


def apply_theme(app: QApplication) -> None:
    """Fusion style with a dark palette and the stylesheet above."""
    app.setStyle("Fusion")
    p = QPalette()
    p.setColor(QPalette.ColorRole.Window, WINDOW)
    p.setColor(QPalette.ColorRole.WindowText, TEXT)
    p.setColor(QPalette.ColorRole.Base, BASE)
    p.setColor(QPalette.ColorRole.AlternateBase, PANEL)
    p.setColor(QPalette.ColorRole.ToolTipBase, BASE)
    p.setColor(QPalette.ColorRole.ToolTipText, TEXT)
    p.setColor(QPalette.ColorRole.Text, TEXT)
    p.setColor(QPalette.ColorRole.Button, QColor(68, 68, 68))
    p.setColor(QPalette.ColorRole.ButtonText, TEXT)
    p.setColor(QPalette.ColorRole.BrightText, QColor(255, 255, 255))
    p.setColor(QPalette.ColorRole.Highlight, ACCENT)
    p.setColor(QPalette.ColorRole.HighlightedText, QColor(0, 0, 0))
    p.setColor(QPalette.ColorRole.PlaceholderText, TEXT_DIM)
    for role in (QPalette.ColorRole.Text, QPalette.ColorRole.WindowText, QPalette.ColorRole.ButtonText):
        p.setColor(QPalette.ColorGroup.Disabled, role, QColor(120, 120, 120))
    app.setPalette(p)
    app.setStyleSheet(STYLESHEET)
