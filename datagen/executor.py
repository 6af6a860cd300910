"""Where the work of a command runs: this host's processes, a Ray cluster, or one shard of it.

One interface for ``neucomp datagen`` (one task per scene), ``neucomp run``
(batch replay, one task per photo) and ``neucomp eval`` (one task per
evaluation shard):

- ``--executor local`` (the default): a process pool on this host, as
  before; Ray is not imported.
- ``--executor ray [--address auto|HOST:PORT]``: one Ray task per item, each
  asking for ``--num-cpus`` CPUs, retried by Ray (``--retries``) when its
  worker process or its node dies.  Without ``--address`` a Ray instance is
  started for this run on this host alone.  Ray is imported only here, only
  then (``import ray`` takes seconds; the app and batch replay never pay it).
- ``--shard I/N`` (with either executor): this run does item ``k`` only if
  ``k % N == I``, for clusters without Ray (Slurm arrays, ssh loops); each
  shard writes its own folder, and ``neucomp datagen merge`` joins them.

Who writes: the tasks *return* their result (a scene's EXR bytes) to the
driver, which writes it into the output folder atomically (temporary name and
rename, :mod:`renderer.atomic`) while it holds the folder's lock.  So the
workers need no shared filesystem, a worker killed mid-task leaves nothing
in the folder, a task that Ray runs twice (a retry after a lost node whose
first result got through) writes the same bytes under the same name once
more, and one process alone writes into a folder, as on the local path.  A
128-px scene is a few MB against seconds of rendering, so moving the bytes
through Ray's object store costs little (see the README's "On a cluster").

:class:`RayTasks` is the Ray side: a bounded window of tasks in flight
(about two per CPU of the cluster, re-read as nodes come and go), results in
completion order, and the figures a progress bar shows (nodes and CPUs
alive, and retries: each finished task says which attempt it was, as Ray
counts them).  :class:`LocalTasks` is the same interface on a process pool.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import socket
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator

from renderer.errors import InputError, NeucompError

EXECUTORS = ("local", "ray")
#: Ray's retries of a task whose worker or node died (system failures; an
#: exception raised by the task itself is not retried: it would raise again).
DEFAULT_RETRIES = 3
#: Tasks kept in flight per CPU of the cluster (enough to keep every CPU busy
#: while the driver writes results, few enough to hold little in memory).
IN_FLIGHT_PER_CPU = 2


class TaskFailedError(NeucompError):
    """A task failed for good: its worker or node died more often than the retries allow."""


@dataclass(frozen=True)
class Shard:
    """Item ``k`` belongs to shard ``index`` of ``count`` when ``k % count == index``."""

    index: int
    count: int

    @classmethod
    def parse(cls, text: str) -> Shard:
        """``"I/N"`` (0 <= I < N) to a Shard; raises :class:`InputError` otherwise."""
        try:
            i, n = (int(x) for x in str(text).split("/"))
        except ValueError:
            raise InputError(f"--shard: expected I/N (for example 0/4), got {text!r}") from None
        if n < 1 or not 0 <= i < n:
            raise InputError(f"--shard: I/N needs 0 <= I < N, got {text!r}")
        return cls(i, n)

    def owns(self, k: int) -> bool:
        return int(k) % self.count == self.index

    def select(self, items: Iterable[int]) -> list[int]:
        return [k for k in items if self.owns(k)]

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"


@dataclass(frozen=True)
class ExecutorSpec:
    """How a command runs its tasks (from its command line, :func:`spec_from_args`).

    Attributes
    ----------
    kind : ``local`` or ``ray``.
    address : str or None, the Ray cluster (``auto``, ``HOST:PORT``); None:
        start a Ray instance on this host for the run.
    num_cpus : float, CPUs each Ray task asks for.
    retries : int, Ray's retries of a task whose worker or node died.
    workers : int or None, local processes (local executor; also the CPUs of
        a Ray instance started without ``address``).
    shard : Shard or None.
    """

    kind: str = "local"
    address: str | None = None
    num_cpus: float = 1.0
    retries: int = DEFAULT_RETRIES
    workers: int | None = None
    shard: Shard | None = None

    def validate(self) -> ExecutorSpec:
        if self.kind not in EXECUTORS:
            raise InputError(f"--executor: one of {', '.join(EXECUTORS)}, got {self.kind!r}")
        if self.kind != "ray" and self.address is not None:
            raise InputError("--address: only with --executor ray")
        if not (self.num_cpus > 0):
            raise InputError(f"--num-cpus: must be positive, got {self.num_cpus!r}")
        if self.retries < 0:
            raise InputError(f"--retries: must be 0 or more, got {self.retries!r}")
        return self


def add_executor_arguments(parser: argparse.ArgumentParser, what: str = "item") -> None:
    """Add ``--executor``, ``--address``, ``--num-cpus``, ``--retries`` and ``--shard``."""
    g = parser.add_argument_group("where it runs")
    g.add_argument("--executor", choices=EXECUTORS, default="local",
                   help=f"local: this host (default); ray: one Ray task per {what} on a Ray cluster")
    g.add_argument("--address", metavar="auto|HOST:PORT", default=None,
                   help="the Ray cluster to use (with --executor ray; default: a Ray instance on this host "
                        "for this run alone)")
    g.add_argument("--num-cpus", type=float, default=1.0, metavar="C",
                   help=f"CPUs each Ray task asks for (default 1; one {what} per task)")
    g.add_argument("--retries", type=int, default=DEFAULT_RETRIES, metavar="R",
                   help=f"Ray's retries of a task whose worker or node died (default {DEFAULT_RETRIES})")
    g.add_argument("--shard", type=_shard_arg, default=None, metavar="I/N",
                   help=f"do only the {what}s k with k %% N == I (clusters without Ray; 0 <= I < N)")


def _shard_arg(text: str) -> Shard:
    try:
        return Shard.parse(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--shard: ")) from None


def spec_from_args(args, workers: int | None = None) -> ExecutorSpec:
    """The :class:`ExecutorSpec` of parsed arguments (see :func:`add_executor_arguments`)."""
    return ExecutorSpec(kind=args.executor, address=args.address, num_cpus=float(args.num_cpus),
                        retries=int(args.retries), workers=workers, shard=args.shard).validate()


@dataclass
class Completed:
    """One finished task: its item, what it returned, and where it ran."""

    key: Any
    value: Any
    host: str
    pid: int
    seconds: float


# ------------------------------------------------------------------ Ray ----

_SHARED_CACHE: dict = {}


def _attempt_number() -> int:
    """Which attempt of its task this is on a Ray worker (0: the first; Ray counts them)."""
    try:
        import ray
        return int(ray._private.worker.global_worker.core_worker.get_current_task_attempt_number())
    except Exception:         # another Ray version without it: retries are not counted
        return 0


def neucomp_task(fn_name: str, shared: bytes, key: Any) -> dict:
    """The body of every Ray task: ``fn(shared, key)``, timed and labelled with its host and attempt.

    Runs on a Ray worker (its process title: ``ray::neucomp_task``); imports
    ``fn`` (``"module:function"``) and unpickles ``shared`` once per worker.
    ``attempt`` is Ray's count of this task's earlier attempts (retries after
    its worker or node died), which the driver adds up.
    """
    t0 = time.perf_counter()
    import hashlib
    import importlib
    import pickle
    module, _, name = fn_name.partition(":")
    fn = getattr(importlib.import_module(module), name)
    digest = hashlib.sha256(shared).digest()
    if digest not in _SHARED_CACHE:          # one plan per worker process, unpickled once
        _SHARED_CACHE.clear()
        _SHARED_CACHE[digest] = pickle.loads(shared)
    value = fn(_SHARED_CACHE[digest], key)
    return {"key": key, "value": value, "host": socket.gethostname(), "pid": os.getpid(),
            "seconds": time.perf_counter() - t0, "attempt": _attempt_number()}


def ray_or_error():
    """``import ray``, or an :class:`InputError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise InputError("--executor ray: Ray is not installed (pip install 'neucomp[ray]', "
                         "or 'make setup', which installs it with the test extras)") from None
    return ray


def _check_reachable(address: str, timeout: float = 10.0) -> None:
    """An :class:`InputError` at once when ``HOST:PORT`` takes no connection
    (``ray.init`` would retry for minutes); ``auto`` and ``ray://`` are left to Ray."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise InputError(f"--address: expected auto or HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise InputError(f"--address {address}: no Ray head answers there ({exc.strerror or exc}); start one "
                         f"with 'ray start --head --port={port}', or check the address") from None


class RayTasks:
    """Run ``fn(shared, key)`` for many keys, one Ray task each; results in completion order.

    Use as a context manager: entering connects to (or starts) the cluster
    and puts ``shared`` in its object store once; leaving cancels what is
    still running and disconnects.  ``fn`` must be importable on the workers
    (a module-level function of an installed package: it travels by name),
    ``shared`` picklable with the standard :mod:`pickle`.

    Parameters
    ----------
    spec : ExecutorSpec (kind ``ray``).
    fn : callable(shared, key) -> picklable value.
    shared : anything picklable (the plan of a run).
    log : callable(str), optional.
    """

    def __init__(self, spec: ExecutorSpec, fn: Callable, shared: Any, *, log=None):
        self.spec = spec
        self.fn = fn
        self.shared = shared
        self.log = log or (lambda msg: None)
        self.submitted = 0
        self.completed = 0
        self._ray = None
        self._started_ray = False
        self._pending: dict = {}
        self._stats = {"nodes": 0, "cpus": 0.0, "retries": 0}
        self._stats_at = 0.0

    # connection ---------------------------------------------------------
    def __enter__(self) -> RayTasks:
        ray = ray_or_error()
        import logging
        self._ray = ray
        if not ray.is_initialized():
            kwargs = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
                          configure_logging=True)
            if self.spec.address is None:
                kwargs["num_cpus"] = int(self.spec.workers or 1)
            else:
                _check_reachable(self.spec.address)
            try:
                ray.init(address=self.spec.address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = self.spec.address or "a local Ray instance"
                raise InputError(f"--executor ray: cannot connect to {where}: {exc}") from None
            self._started_ray = True
        try:
            import pickle
            self._fn_name = f"{self.fn.__module__}:{self.fn.__qualname__}"
            self._shared_ref = ray.put(pickle.dumps(self.shared, protocol=pickle.HIGHEST_PROTOCOL))
            self._remote = ray.remote(neucomp_task).options(
                num_cpus=self.spec.num_cpus, max_retries=self.spec.retries, retry_exceptions=False)
            self._refresh_stats(force=True)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        ray = self._ray
        if ray is None:
            return
        for ref in list(self._pending):
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        self._pending.clear()
        if self._started_ray:
            with contextlib.suppress(Exception):
                ray.shutdown()
        self._ray = None

    # figures ------------------------------------------------------------
    def _refresh_stats(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._stats_at < 2.0:
            return
        self._stats_at = now
        ray = self._ray
        with contextlib.suppress(Exception):
            nodes = [n for n in ray.nodes() if n.get("Alive")]
            self._stats["nodes"] = len(nodes)
            self._stats["cpus"] = float(sum(n.get("Resources", {}).get("CPU", 0.0) for n in nodes))

    def stats(self) -> dict:
        """``nodes`` and ``cpus`` alive in the cluster, ``retries`` so far, ``running`` tasks."""
        return dict(self._stats, running=len(self._pending))

    def _window(self) -> int:
        cpus = max(self._stats["cpus"], self.spec.num_cpus)
        return max(2, int(IN_FLIGHT_PER_CPU * cpus / self.spec.num_cpus))

    # running ------------------------------------------------------------
    def run(self, keys: Iterable, *, heartbeat: float = 1.0) -> Iterator[Completed | None]:
        """Yield a :class:`Completed` per key as tasks finish, and None every ``heartbeat`` s without one.

        Raises
        ------
        NeucompError
            A task raised it (the task's own exception, re-raised here).
        TaskFailedError
            A task failed for good (its worker or node died more than
            ``spec.retries`` times, ...), naming the key.
        """
        ray = self._ray
        todo = list(keys)
        todo.reverse()
        while todo or self._pending:
            while todo and len(self._pending) < self._window():
                key = todo.pop()
                ref = self._remote.remote(self._fn_name, self._shared_ref, key)
                self._pending[ref] = key
                self.submitted += 1
            ready, _ = ray.wait(list(self._pending), num_returns=1, timeout=heartbeat)
            self._refresh_stats()
            if not ready:
                yield None
                continue
            for ref in ready:
                key = self._pending.pop(ref)
                try:
                    out = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, NeucompError):
                        raise cause from None
                    raise TaskFailedError(f"task {key!r} failed on the Ray cluster: {exc}") from None
                except ray.exceptions.RayError as exc:
                    raise TaskFailedError(f"task {key!r} failed on the Ray cluster after "
                                       f"{self.spec.retries} retries: {exc}") from None
                self.completed += 1
                self._stats["retries"] += int(out.get("attempt", 0))
                yield Completed(out["key"], out["value"], out["host"], out["pid"], out["seconds"])
        self._refresh_stats(force=True)


# ---------------------------------------------------------------- local ----

_LOCAL_FN: Callable | None = None
_LOCAL_SHARED: Any = None


def _local_init(fn, shared, parent_pid) -> None:
    global _LOCAL_FN, _LOCAL_SHARED
    from .parent_death import die_with_parent
    die_with_parent(parent_pid)
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent handles Ctrl-C
    _LOCAL_FN, _LOCAL_SHARED = fn, shared


def _local_call(key) -> dict:
    t0 = time.perf_counter()
    value = _LOCAL_FN(_LOCAL_SHARED, key)
    return {"key": key, "value": value, "host": socket.gethostname(), "pid": os.getpid(),
            "seconds": time.perf_counter() - t0}


class LocalTasks:
    """:class:`RayTasks`' interface on this host: a process pool (``spec.workers``; 1: this process)."""

    def __init__(self, spec: ExecutorSpec, fn: Callable, shared: Any, *, log=None):
        self.spec = spec
        self.fn = fn
        self.shared = shared
        self.completed = 0
        self._pool = None

    def __enter__(self) -> LocalTasks:
        workers = int(self.spec.workers or 1)
        if workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor
            self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                             initializer=_local_init, initargs=(self.fn, self.shared, os.getpid()))
        return self

    def __exit__(self, *exc) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            with contextlib.suppress(Exception):
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)

    def stats(self) -> dict:
        return {"nodes": 1, "cpus": float(self.spec.workers or 1), "retries": 0}

    def run(self, keys: Iterable, *, heartbeat: float = 1.0) -> Iterator[Completed | None]:
        keys = list(keys)
        if self._pool is None:
            for key in keys:
                t0 = time.perf_counter()
                value = self.fn(self.shared, key)
                self.completed += 1
                yield Completed(key, value, socket.gethostname(), os.getpid(), time.perf_counter() - t0)
            return
        from concurrent.futures import FIRST_COMPLETED, wait
        pending = {self._pool.submit(_local_call, k) for k in keys}
        while pending:
            done, pending = wait(pending, timeout=heartbeat, return_when=FIRST_COMPLETED)
            if not done:
                yield None
            for fut in done:
                out = fut.result()
                self.completed += 1
                yield Completed(out["key"], out["value"], out["host"], out["pid"], out["seconds"])


def open_tasks(spec: ExecutorSpec, fn: Callable, shared: Any, *, log=None):
    """:class:`RayTasks` or :class:`LocalTasks` for ``spec`` (a context manager)."""
    return (RayTasks if spec.kind == "ray" else LocalTasks)(spec, fn, shared, log=log)


def host_name() -> str:
    """This host's name, as the manifests record it."""
    return socket.gethostname()
