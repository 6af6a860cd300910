"""What a run of frames costs the whole process: CPU time of all its threads, minor page
faults, and how many full-frame buffers came back from :data:`renderer.frame_buffers.FRAMES`.

``bench pipeline`` and ``bench gui`` report these per frame beside their wall-clock
figures, so the engine alone and the app can be compared on more than time (session 11
found the app spending 130 ms of CPU and 3,371 page faults a 1080p frame against 75 ms
and 838 in ``bench pipeline``).
"""
from __future__ import annotations

import os
import resource
from dataclasses import dataclass


@dataclass(frozen=True)
class ProcessCost:
    """A snapshot of the process's counters (:func:`snapshot`)."""

    cpu_s: float            #: user + system CPU seconds of every thread so far
    minor_faults: int       #: minor page faults so far
    buffers_reused: int     #: FRAMES.reused so far
    buffers_made: int       #: FRAMES.made so far (new buffers, pooled or not)


def snapshot() -> ProcessCost:
    """The process's counters now."""
    from renderer.frame_buffers import FRAMES
    use = resource.getrusage(resource.RUSAGE_SELF)
    return ProcessCost(use.ru_utime + use.ru_stime, use.ru_minflt, FRAMES.reused, FRAMES.made)


def per_frame(before: ProcessCost, after: ProcessCost, frames: int) -> dict:
    """The counters' growth from ``before`` to ``after`` over ``frames`` frames.

    Returns
    -------
    dict with ``cpu_ms_per_frame`` (all threads' CPU ms a frame; above the wall time when
    threads run side by side), ``minor_faults_per_frame`` and ``frame_buffers_reused``
    (the share of full-frame buffers asked for that were recycled, None when none was
    asked for).
    """
    n = max(1, int(frames))
    asked = (after.buffers_reused - before.buffers_reused) + (after.buffers_made - before.buffers_made)
    return {"cpu_ms_per_frame": round((after.cpu_s - before.cpu_s) * 1000.0 / n, 2),
            "minor_faults_per_frame": round((after.minor_faults - before.minor_faults) / n, 1),
            "frame_buffers_reused": round((after.buffers_reused - before.buffers_reused) / asked, 3) if asked else None}


def rss_mb(pid: int | None) -> float | None:
    """The resident memory (MB) of the running process ``pid`` (Linux's ``/proc/PID/status``;
    None for None or where it cannot be read)."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{int(pid)}/status") as f:
            kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
    except (OSError, StopIteration, ValueError):
        return None
    return round(kb / 1024.0, 1)


def child_cpu_s(pid: int | None) -> float:
    """User + system CPU seconds so far of the running process ``pid`` (Linux's
    ``/proc/PID/stat``; 0.0 for None or where it cannot be read)."""
    if pid is None:
        return 0.0
    try:
        with open(f"/proc/{int(pid)}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0
