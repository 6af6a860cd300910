"""Atomic file writes: a user's file or a dataset scene is written to a
temporary name in the same folder, flushed to disk and renamed over the final
name, so an interrupted or failed write never leaves a partial file there and
never damages the previous version.

The temporary is ``.<final name>.tmp-<8 random characters><suffix>``, created
with ``O_CREAT | O_EXCL`` and mode ``0o666`` (the kernel applies the umask, as
for a plain ``open()``): the process umask is never changed or read, so
writes from several threads cannot race on it.  While a write is in flight
its temporary is held under an exclusive ``flock``; a process killed mid-write
(SIGKILL, power loss) leaves the temporary behind, unlocked, and
:func:`remove_stale_temporaries` removes exactly those.
"""
from __future__ import annotations

import contextlib
import os
import re
import secrets
import time
from pathlib import Path
from typing import Iterator

try:  # POSIX; elsewhere temporaries are told apart by age only
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

#: Marker between the final name and the random part of a temporary's name.
TEMP_MARKER = ".tmp-"
_TOKEN_CHARS = "abcdefghijklmnopqrstuvwxyz0123456789_"
_TOKEN_LEN = 8
#: Temporaries of this module: ``.<final>.tmp-<token><suffix>``.
_TEMP_NAME = re.compile(r"\.(?P<final>.+)\.tmp-[a-z0-9_]{8}(?P<suffix>.*)")
#: Temporaries of the earlier version (tempfile.mkstemp): ``.<final>.<token><final suffix>``.
_LEGACY_NAME = re.compile(r"\.(?P<final>.+)\.[a-z0-9_]{8}(?P<suffix>\.[^.]*)?")


def temporary_name(final_name: str, suffix: str | None = None) -> str:
    """A fresh temporary file name for ``final_name`` (no folder).

    Parameters
    ----------
    final_name : str
        Base name of the final file.
    suffix : str, optional
        End of the temporary name; defaults to the final name's suffix.

    Returns
    -------
    str
        ``.<final_name>.tmp-<8 random characters><suffix>``.
    """
    if suffix is None:
        suffix = Path(final_name).suffix
    token = "".join(secrets.choice(_TOKEN_CHARS) for _ in range(_TOKEN_LEN))
    return f".{final_name}{TEMP_MARKER}{token}{suffix}"


def is_temporary_name(name: str) -> bool:
    """True when ``name`` (a base name) is one :func:`atomic_path` makes.

    Also recognises the names of the earlier ``tempfile.mkstemp`` version
    (``.<final>.<8 characters><final's suffix>``, for finals with a
    suffix), so temporaries left by
    older runs are cleaned up too.

    Parameters
    ----------
    name : str

    Returns
    -------
    bool
    """
    m = _TEMP_NAME.fullmatch(name)
    if m is not None:
        return True
    m = _LEGACY_NAME.fullmatch(name)
    # only with a suffix: ".name.abcdefgh" alone is too plain a name to remove
    return m is not None and bool(m.group("suffix")) and m.group("suffix") == Path(m.group("final")).suffix


def _create_locked(folder: Path, final_name: str, suffix: str | None) -> tuple[Path, int | None]:
    """Create a new empty temporary (mode 0o666 less the umask, by the
    kernel) and return it with an fd that holds an exclusive flock on it
    (None without fcntl)."""
    for _ in range(100):
        tmp = folder / temporary_name(final_name, suffix)
        try:
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        except FileExistsError:
            continue
        if fcntl is None:
            os.close(fd)
            return tmp, None
        try:
            # Blocks only while remove_stale_temporaries examines it; if that
            # removed the name meanwhile, take another one.
            fcntl.flock(fd, fcntl.LOCK_EX)
            if os.stat(tmp).st_ino == os.fstat(fd).st_ino:
                return tmp, fd
        except FileNotFoundError:
            pass
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)
    raise FileExistsError(f"{folder}: could not create a temporary file for {final_name}")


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

    Yields
    ------
    Path
        The temporary file (created empty, with the mode a plain ``open()``
        would give it); the caller writes the whole file there.

    Notes
    -----
    If the block raises, the temporary file is removed and ``path`` is
    untouched.  On success the file is fsynced, renamed over ``path`` and the
    folder fsynced.  The umask is neither changed nor read.
    """
    final = Path(path)
    folder = final.parent if str(final.parent) else Path(".")
    tmp, lock_fd = _create_locked(folder, final.name, suffix)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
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
    finally:
        if lock_fd is not None:
            os.close(lock_fd)


def atomic_write_bytes(path: str | os.PathLike, data) -> None:
    """Write ``data`` (bytes or any buffer) to ``path`` atomically (temporary name, fsync, rename).

    Parameters
    ----------
    path : str or PathLike
        Final file name.  Its folder must exist.
    data : bytes or buffer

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
    """Write UTF-8 ``text`` to ``path`` atomically.

    Parameters
    ----------
    path : str or PathLike
        Final file name.  Its folder must exist.
    text : str
    """
    atomic_write_bytes(path, text.encode("utf-8"))


def remove_stale_temporaries(folder: str | os.PathLike, *, pattern: str | re.Pattern | None = None,
                             older_than: float | None = None) -> list[Path]:
    """Remove the temporaries that killed writers left in ``folder``.

    A file is removed only if its name is a temporary's (:func:`is_temporary_name`,
    or ``pattern``), no live :func:`atomic_path` holds it (its flock can be
    taken: a killed process's lock is gone with it) and, when ``older_than``
    is given, it was last modified before that time.  Other files are never
    touched; sub-folders are not searched.

    Parameters
    ----------
    folder : str or PathLike
        Folder to clean; a missing folder is nothing to clean.
    pattern : str or compiled regex, optional
        Names (``re.fullmatch``) to treat as temporaries instead of this
        module's naming, e.g. a dataset's ``r"\\.scene_.*"``.
    older_than : float, optional
        Seconds since the epoch (``time.time()``): only files modified
        before it are removed, e.g. the time a folder lock was taken.
        Without ``fcntl`` (Windows) a file younger than 60 s is kept when
        this is not given.

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    if isinstance(pattern, str):
        pattern = re.compile(pattern)
    if fcntl is None and older_than is None:
        older_than = time.time() - 60.0
    removed = []
    for entry in sorted(folder.iterdir()):
        name = entry.name
        if not (pattern.fullmatch(name) if pattern is not None else is_temporary_name(name)):
            continue
        try:
            if not entry.is_file() or entry.is_symlink():
                continue
            if older_than is not None and entry.stat().st_mtime >= older_than:
                continue
        except OSError:
            continue
        if _unlink_if_unlocked(entry):
            removed.append(entry)
    return removed


def _unlink_if_unlocked(path: Path) -> bool:
    """Unlink ``path`` unless a live writer holds its flock."""
    if fcntl is None:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
            return True
        return False
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False          # a live writer holds it
        # Unlink while holding the lock, and only the file that was locked.
        try:
            if os.stat(path).st_ino != os.fstat(fd).st_ino:
                return False
            path.unlink()
        except FileNotFoundError:
            return False
        return True
    finally:
        os.close(fd)
