"""Reading a file the user named, with the checks every reader shares."""
from __future__ import annotations

import io
import os
import stat
from pathlib import Path

from .errors import InputError


def _what_it_is(mode: int) -> str:
    """Plain-words kind of a file that is not a regular file."""
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def open_user_file(path: str | os.PathLike, kind: str) -> tuple[io.BufferedReader, int]:
    """Open a user's file for reading, refusing anything but a regular file.

    The path is checked with ``os.stat`` before it is opened (so a named pipe
    or a device never blocks the caller), opened with ``O_NONBLOCK`` and
    checked again on the open descriptor (so a file swapped in between is
    caught too).

    Parameters
    ----------
    path : str or PathLike
        The file.
    kind : str
        What the file should be ("an image file", "a layer stack", "a graph
        file"), for the messages.

    Returns
    -------
    file : io.BufferedReader
        Open in binary mode; the caller closes it.
    size : int
        Its size in bytes (more than 0).

    Raises
    ------
    InputError
        Naming the file: it does not exist, is a folder, a named pipe, a
        device or a socket, cannot be read, or is empty.
    """
    name = os.fspath(path)
    try:
        st = os.stat(name)
    except FileNotFoundError:
        raise InputError(f"{name} does not exist") from None
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    _check_mode(name, st.st_mode, kind)
    try:
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
                     | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        _check_mode(name, st.st_mode, kind)
        if st.st_size == 0:
            raise InputError(f"{name} is empty (0 bytes)")
        handle = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    return handle, int(st.st_size)


def _check_mode(name: str, mode: int, kind: str) -> None:
    if stat.S_ISDIR(mode):
        raise InputError(f"{name} is a folder, not {kind}")
    if not stat.S_ISREG(mode):
        raise InputError(f"{name} is {_what_it_is(mode)}, not {kind}: only regular files are read")


def read_user_bytes(path: str | os.PathLike, kind: str) -> bytes:
    """The whole content of a user's file.

    Parameters
    ----------
    path : str or PathLike
        The file.
    kind : str
        What the file should be ("an image file", "a layer stack", "a graph
        file"), for the message when the path is a folder.

    Returns
    -------
    bytes
        The file's content (never empty).

    Raises
    ------
    InputError
        Naming the file: it does not exist, is a folder or not a regular file
        (named pipe, device, socket), cannot be read, or is empty.
    """
    name = os.fspath(path)
    handle, _ = open_user_file(Path(name), kind)
    try:
        with handle:
            data = handle.read()
    except OSError as exc:
        raise InputError(f"{name} cannot be read: {exc.strerror or exc}") from None
    if not data:
        raise InputError(f"{name} is empty (0 bytes)")
    return data
