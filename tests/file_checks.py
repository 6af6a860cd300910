"""Helpers shared by the tests of the file writers (image_io, layer_stack)."""
from __future__ import annotations

import contextlib
from pathlib import Path

import pytest

from renderer.errors import InputError


def raises_naming(path, fn, *args, **kwargs) -> str:
    """Call ``fn``, expect an InputError whose message names ``path``'s file; return the message."""
    with pytest.raises(InputError) as info:
        fn(*args, **kwargs)
    message = str(info.value)
    assert Path(path).name in message, message
    return message


@contextlib.contextmanager
def read_only_folder(parent: Path, mode: int = 0o555):
    """A new folder ``parent/ro`` with ``mode`` for the block (restored after, so tmp_path can be cleaned)."""
    folder = parent / "ro"
    folder.mkdir()
    folder.chmod(mode)
    try:
        yield folder
    finally:
        folder.chmod(0o755)
