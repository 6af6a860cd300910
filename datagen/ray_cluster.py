"""A real Ray cluster on this host for the tests and the overhead benchmark: ``ray start --head``.

:class:`LocalRayHead` starts ``ray start --head --block`` on the loopback
interface with a given number of CPUs, in its own session (process group)
and its own temporary folder, with a fresh authentication token (Ray 2.61
turns token authentication on by default; drivers pass it in
``RAY_AUTH_TOKEN``, see :meth:`LocalRayHead.env`), and waits until a driver
can connect.  Leaving it stops the whole cluster: SIGTERM to the head's
process group, then SIGKILL to the group and to every process descended
from the head (Ray's workers live in process groups of their own), so
nothing is left behind even when a test fails.  It never runs ``ray stop``,
which would stop every Ray cluster of the user on this host.
"""
from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        kids.setdefault(ppid, []).append(int(entry.name))
    return kids


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (Linux ``/proc``)."""
    kids = _children()
    found, todo = [], [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            found.append(c)
            todo.append(c)
    return found


def process_title(pid: int) -> str:
    """A process's command line as ``ps`` shows it (Ray's workers: ``ray::<task>``)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


class LocalRayHead:
    """``ray start --head`` on 127.0.0.1 with ``num_cpus`` CPUs, stopped on exit.

    Attributes (once entered)
    -------------------------
    address : str, ``127.0.0.1:PORT`` for ``--address``.
    token : str, the cluster's authentication token.
    pid : int, the ``ray start`` process (the head of its process group).
    """

    def __init__(self, num_cpus: int = 2, *, object_store_mb: int = 256, start_timeout: float = 120.0,
                 worker_niceness: int | None = None):
        self.num_cpus = int(num_cpus)
        #: None: Ray's default (its workers run at nice 15); 0: as the local executor's processes.
        self.worker_niceness = worker_niceness
        self.object_store_mb = int(object_store_mb)
        self.start_timeout = start_timeout
        self.address = ""
        self.token = secrets.token_hex(32)
        self.proc: subprocess.Popen | None = None
        self.pid = 0
        self._tmp = ""
        self.left: list[int] = []      #: processes of the cluster still alive after stop() (none)

    def env(self, base: dict | None = None) -> dict:
        """An environment for a driver of this cluster (its token, no usage statistics)."""
        env = dict(os.environ if base is None else base)
        env.update(RAY_AUTH_TOKEN=self.token, RAY_USAGE_STATS_ENABLED="0")
        env.pop("RAY_ADDRESS", None)
        return env

    def __enter__(self) -> LocalRayHead:
        ray_cli = Path(sys.executable).with_name("ray")
        if not ray_cli.exists():
            raise RuntimeError(f"{ray_cli} is missing: Ray is not installed in this environment (make setup)")
        # Short: Ray's Unix sockets live below it (108-byte limit).
        self._tmp = tempfile.mkdtemp(prefix="nray", dir="/tmp")
        port = _free_port()
        self.address = f"127.0.0.1:{port}"
        cmd = [str(ray_cli), "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
               f"--num-cpus={self.num_cpus}", "--num-gpus=0",
               f"--object-store-memory={self.object_store_mb << 20}", "--include-dashboard=false",
               "--disable-usage-stats", f"--temp-dir={self._tmp}"]
        log = open(os.path.join(self._tmp, "head.log"), "wb")
        env = self.env()
        if self.worker_niceness is not None:
            env["RAY_worker_niceness"] = str(int(self.worker_niceness))
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        log.close()
        self.pid = self.proc.pid
        try:
            self._wait_until_ready()
        except BaseException:
            self.stop()
            raise
        return self

    def _wait_until_ready(self) -> None:
        deadline = time.monotonic() + self.start_timeout
        host, port = self.address.split(":")
        log = Path(self._tmp) / "head.log"
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"ray start --head exited ({self.proc.returncode}): "
                                   f"{log.read_text(errors='replace')[-2000:]}")
            text = log.read_text(errors="replace") if log.exists() else ""
            if "Ray runtime started" in text:
                with contextlib.suppress(OSError), socket.create_connection((host, int(port)), timeout=1.0):
                    return
            time.sleep(0.2)
        raise RuntimeError(f"ray start --head did not start within {self.start_timeout:.0f} s: "
                           f"{log.read_text(errors='replace')[-2000:]}")

    def workers(self, title: str = "ray::") -> list[int]:
        """Live processes of this cluster whose title starts with ``title`` (its task workers)."""
        return [p for p in descendants(self.pid) if _alive(p) and process_title(p).startswith(title)]

    def driver_log(self, pid: int, tail: int = 4000) -> str:
        """The end of Ray's own log of the driver process ``pid`` on this cluster ('' if none).

        Ray writes a driver's C++ messages, a crash's stack included, to
        ``session_*/logs/python-core-driver-*_<pid>.log`` below the head's
        folder, not to the driver's stderr: a driver killed by a signal shows
        nothing else.
        """
        logs = sorted(Path(self._tmp).glob(f"session_*/logs/python-core-driver-*_{int(pid)}.log")) if self._tmp else []
        return "".join(f"--- {log.name}\n{log.read_text(errors='replace')[-tail:]}" for log in logs)

    def stop(self, grace: float = 5.0) -> None:
        """Stop every process of the cluster (idempotent) and remove its temporary folder."""
        if self.proc is None:
            return
        procs = set(descendants(self.pid)) | {self.pid}
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(_alive(p) for p in procs):
            procs |= set(descendants(self.pid))
            time.sleep(0.1)
        procs |= set(descendants(self.pid))
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)
        for p in procs:
            if _alive(p):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(p, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)
        time.sleep(0.2)
        self.left = sorted(p for p in procs if _alive(p))
        self.proc = None
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __exit__(self, *exc) -> None:
        self.stop()
