"""Reading a file the user named, with the checks every reader shares."""
from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError


def read_user_bytes(path: str | os.PathLike, kind: str) -> bytes:
    """The whole content of a user's file.

    Parameters
    ----------
    path : str or PathLike
        The file.
    kind : str
        What the file should be ("an image file", "a layer stack", "a graph
        file"), for the message when the path is a folder.

    Raises
    ------
    InputError
        Naming the file: it does not exist, is a folder, cannot be read, or is
        empty.
    """
    name = os.fspath(path)
    p = Path(name)
    if not p.exists():
        raise InputError(f"{name} does not exist")
    if p.is_dir():
        raise InputError(f"{name} is a folder, not {kind}")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if not data:
        raise InputError(f"{name} is empty (0 bytes)")
    return data
