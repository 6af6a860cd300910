"""Imports every built-in node module so that each registers its types."""
from . import camera_nodes, compositing_nodes, io_nodes, lighting_nodes, net_nodes, object_nodes, render_nodes  # noqa: F401
