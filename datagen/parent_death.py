"""Worker processes that die with their parent.

A dataset worker renders scene after scene into the dataset folder.  When its
parent ``neucomp datagen`` is stopped normally (Ctrl-C, SIGTERM, a full
disk) the parent stops its workers itself; when the parent is killed
outright (SIGKILL, the out-of-memory killer) nothing would, and the orphans
would go on rendering into a folder that the next run may already be
resuming.  On Linux, :func:`die_with_parent` asks the kernel
(``prctl(PR_SET_PDEATHSIG)``) to send the worker SIGTERM the moment its
parent dies; elsewhere it does nothing.

The kernel ties the request to the *thread* that started the worker: the
pool's processes are started by the thread that calls
:func:`datagen.dataset.generate` (``ProcessPoolExecutor.submit``), which
outlives them.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

#: ``PR_SET_PDEATHSIG`` of ``<linux/prctl.h>``.
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None, sig: int = signal.SIGTERM) -> bool:
    """Have this process receive ``sig`` when its parent process dies (Linux).

    Parameters
    ----------
    parent_pid : int, optional
        The pid of the parent that started this process.  When given and the
        process's parent is already another one (the parent died before this
        call, and the process was handed to init or a subreaper), ``sig`` is
        sent to this process at once.
    sig : int
        The signal to receive (default SIGTERM, whose default action ends
        the process even inside a long C call).

    Returns
    -------
    bool
        True when the kernel took the request; False where there is no
        ``prctl`` (not Linux, no C library), in which case nothing changed.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return False
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    if prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        return False
    # The parent may have died between this process's start and the request.
    if parent_pid is not None and os.getppid() != parent_pid:
        os.kill(os.getpid(), sig)
        os._exit(128 + int(sig))        # where a handler or a blocked mask kept ``sig`` from ending it
    return True
