"""Paths inside graph files: relative to the graph file's folder, or
``$RESOURCES/...`` for the bundled resources (so the bundled graphs work
from any working folder)."""
from __future__ import annotations

import os
from pathlib import Path

from resources import RESOURCES_DIR

RESOURCES_TOKEN = "$RESOURCES"


def resolve_path(path: str, base_dir: str | os.PathLike | None) -> str:
    """Absolute path for a path parameter.

    ``$RESOURCES/x`` → the bundled resources folder; ``~`` is expanded; a
    relative path is taken relative to ``base_dir`` (the graph file's folder,
    or the working folder for graphs that were never saved).
    """
    if path.startswith(RESOURCES_TOKEN):
        rest = path[len(RESOURCES_TOKEN):].lstrip("/\\")
        return str(RESOURCES_DIR / rest)
    p = Path(os.path.expanduser(path))
    if not p.is_absolute():
        p = Path(base_dir or os.getcwd()) / p
    return str(p)
