"""Bundled data: demo photo, objects, graphs, models."""
from pathlib import Path

RESOURCES_DIR = Path(__file__).resolve().parent

#: the networks and prior shipped with Neucomp (never an output's default)
SHIPPED_MODELS_DIR = RESOURCES_DIR / "models"


def is_shipped(path) -> bool:
    """Whether ``path`` (a file, a folder or a file stem) lies inside the installed
    package's bundled data (:data:`RESOURCES_DIR`), where no command writes
    unless asked to with ``--overwrite-shipped``."""
    try:
        resolved = Path(path).expanduser().resolve()
    except (OSError, RuntimeError, ValueError):
        return False
    return resolved == RESOURCES_DIR or RESOURCES_DIR in resolved.parents
