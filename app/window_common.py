"""What the main window and its mixins share: the bundled graphs and demo, file
filters, the drag proxy, and the busy cursor."""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QApplication

from nodes.graph_file import load_graph
from renderer.errors import NeucompError
from resources import RESOURCES_DIR

from . import scene

DEFAULT_GRAPH = RESOURCES_DIR / "graphs" / "default.json"
RAW_GRAPH = RESOURCES_DIR / "graphs" / "raw.json"
DEMO_DIR = RESOURCES_DIR / "demo"
#: Drag frames are evaluated at 1/DRAG_PROXY of the photo's resolution when
#: View > Proxy While Dragging is on (the network grid does not change) ...
DRAG_PROXY = 2
#: ... or at a smaller integer fraction, the first that brings the long side to at most
#: this: a 4K photo drags at 1/4 (960×540), as a 1080p one at 1/2 (:func:`drag_proxy`).
DRAG_PROXY_LONG_SIDE = 1024
DEMO_OBJECT = "$RESOURCES/objects/teapot.ply"
PHOTO_FILTER = "Images (*.png *.jpg *.jpeg *.tif *.tiff *.heic *.heif *.hif *.exr *.hdr)"
OBJECT_FILTER = "Objects (*.obj *.ply *.stl *.off *.glb *.gltf)"
GRAPH_FILTER = "Neucomp graphs (*.json)"


def drag_proxy(photo_size: tuple[int, int] | None) -> int:
    """The proxy scale of a drag over a photo of ``photo_size`` (W, H) pixels: at least
    :data:`DRAG_PROXY`, and enough for a long side of at most :data:`DRAG_PROXY_LONG_SIDE`."""
    if not photo_size:
        return DRAG_PROXY
    return max(DRAG_PROXY, -(-max(int(photo_size[0]), int(photo_size[1])) // DRAG_PROXY_LONG_SIDE))


def demo_graph() -> Path:
    """The bundled graph the demo opens: ``default.json``, or ``raw.json``
    (the PRT renderer without networks) while the default has no object."""
    for path in (DEFAULT_GRAPH, RAW_GRAPH):
        try:
            if path.exists() and scene.object_node(load_graph(path)) is not None:
                return path
        except NeucompError:
            continue
    return DEFAULT_GRAPH


class _busy:
    """Wait cursor while reading a file on the GUI thread."""

    def __enter__(self):
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        return self

    def __exit__(self, *exc):
        QApplication.restoreOverrideCursor()
        return False
