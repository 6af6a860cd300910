"""Atomic file writes: a user's file or a dataset scene is written to a
temporary name in the same folder, flushed to disk and renamed over the final
name, so an interrupted or failed write never leaves a partial file there and
never damages the previous version."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    Parameters
    ----------
    path : str or PathLike
        Final file name.  Its folder must exist.
    suffix : str, optional
        Suffix of the temporary name (defaults to the final suffix, so writers
        that pick a codec by extension, like OpenCV's, still work).

    The caller writes the whole file to the yielded path.  If the block raises,
    the temporary file is removed and ``path`` is untouched.
    """
    final = Path(path)
    folder = final.parent if str(final.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=final.suffix if suffix is None else suffix, dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        # mkstemp creates 0600; give the file the mode a plain open() would
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, final)
        with contextlib.suppress(OSError):
            dir_fd = os.open(folder, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data) -> None:
    """Write ``data`` (bytes or any buffer) to ``path`` atomically (temporary name, fsync, rename).

    Raises
    ------
    OSError
        As the system reports it (``errno.ENOSPC`` for a full disk, ...);
        ``path`` is then untouched and no temporary file is left.
    """
    with atomic_path(path) as tmp:
        # os.write, unbuffered: every error surfaces here with its errno
        # (atomic_path fsyncs the file before the rename).
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC | getattr(os, "O_BINARY", 0))
        try:
            view = memoryview(data).cast("B")
            while len(view):
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
