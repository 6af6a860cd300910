"""One writer per output folder: an exclusive ``flock`` on ``<folder>/.neucomp.lock``.

A run that writes into a folder (``neucomp datagen`` into its dataset, a
batch into its output folder, training into its run folder) holds
:func:`folder_lock` for its whole duration; a second run on the same folder,
in another process or another thread, is refused at once with a message
naming the folder and the holder (pid, command, start time).  The lock is the
kernel's: a holder that dies, even by SIGKILL, releases it, so a stale lock
file never blocks the next run.  The lock file is removed when the lock is
released normally; one left by a killed run is simply taken over.
"""
from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Iterator

from .errors import InputError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no locking
    fcntl = None

#: Name of the lock file inside a locked folder.
LOCK_NAME = ".neucomp.lock"


class FolderLockedError(InputError):
    """Another live run holds the folder's lock.

    Attributes
    ----------
    folder : Path, the locked folder.
    holder : str, what the holder wrote into the lock file ("" if unknown).
    """

    def __init__(self, message: str, folder: Path, holder: str):
        super().__init__(message)
        self.folder = folder
        self.holder = holder


class FolderLock:
    """A held folder lock (what :func:`folder_lock` yields).

    Attributes
    ----------
    folder : Path, the locked folder.
    path : Path, its lock file.
    acquired : float, ``time.time()`` when the lock was taken; files a
        killed earlier run left are older (see
        :func:`renderer.atomic.remove_stale_temporaries`).
    """

    def __init__(self, folder: Path, path: Path, fd: int | None, acquired: float):
        self.folder = folder
        self.path = path
        self.acquired = acquired
        self._fd = fd

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            # Unlinked while still held: a waiting process then sees that its
            # file is no longer the lock file and opens the new one.
            with contextlib.suppress(OSError):
                if os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    self.path.unlink()
        finally:
            os.close(fd)


def acquire_folder_lock(folder: str | os.PathLike, what: str = "neucomp") -> FolderLock:
    """Take the lock of ``folder`` (created if missing) or refuse at once.

    Parameters
    ----------
    folder : str or PathLike
        The output folder.
    what : str
        The command taking it, for the refusal a second run gets
        (e.g. ``"neucomp datagen"``).

    Returns
    -------
    FolderLock
        Call :meth:`FolderLock.release` when the run ends (or use
        :func:`folder_lock`).

    Raises
    ------
    FolderLockedError
        Another live process or thread holds the lock; the message names the
        folder and the holder.
    InputError
        The folder cannot be created or the lock file cannot be written.
    """
    folder = Path(folder)
    path = folder / LOCK_NAME
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{folder}: cannot create the output folder ({exc.strerror or exc})") from None
    if fcntl is None:  # pragma: no cover
        return FolderLock(folder, path, None, time.time())
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise InputError(f"{folder}: cannot write the lock file {LOCK_NAME} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            who = f" ({holder})" if holder else ""
            raise FolderLockedError(
                f"{folder} is in use by another run{who}: two runs writing into one folder would "
                f"overwrite each other's files; wait for it to finish, or use another folder "
                f"(the lock is released when that run ends, even if it is killed)", folder, holder) from None
        except OSError as exc:
            os.close(fd)
            raise InputError(f"{folder}: cannot lock {LOCK_NAME} ({exc.strerror or exc})") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:      # the previous holder removed it as we opened it: open the new one
            os.close(fd)
            continue
        acquired = time.time()
        note = (f"pid {os.getpid()}, {what}, since "
                f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime(acquired))}")
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, (note + "\n").encode("utf-8"), 0)
        return FolderLock(folder, path, fd, acquired)
    raise InputError(f"{folder}: cannot take the lock {LOCK_NAME} (it keeps being replaced)")


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "neucomp") -> Iterator[FolderLock]:
    """Hold the lock of ``folder`` for the block (see :func:`acquire_folder_lock`).

    Parameters
    ----------
    folder : str or PathLike
        The output folder (created if missing).
    what : str
        The command taking it, shown to a second run that is refused.

    Yields
    ------
    FolderLock

    Raises
    ------
    FolderLockedError
        Another live run holds it.
    """
    lock = acquire_folder_lock(folder, what)
    try:
        yield lock
    finally:
        lock.release()


def _read_holder(fd: int) -> str:
    try:
        return os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
    except OSError:
        return ""

