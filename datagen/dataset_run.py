"""Generating a dataset (:func:`generate`): the run over the planned scenes on a process
pool or Ray, under the folder lock, with Ctrl-C and SIGTERM keeping every finished
scene, the manifest saved as it goes, and a rerun resuming (:mod:`datagen.dataset`,
which re-exports these names, has the plan, the scene files and the manifest).
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path


from renderer.atomic import remove_stale_temporaries
from renderer.errors import InputError, NeucompError
from renderer.folder_lock import LOCK_NAME, FolderLockedError, acquire_folder_lock

from .ctrl_c import watching

from . import dataset as _ds
from .dataset import (MANIFEST_SAVE_SECONDS, SCENES_DIR, TASKS_PER_WORKER, DatasetPlan, DiskFullError,
                      Interrupted, _init_worker, _worker_scene, _write_manifest, _write_scene_bytes,
                      read_manifest, scene_bytes)


# ------------------------------------------------------------------- run ----

@dataclass
class RunResult:
    """What a run did."""

    done: int            #: scenes present at the end
    rendered: int        #: scenes rendered by this run
    total: int
    seconds: float
    disk_full: bool = False
    retries: int = 0     #: tasks Ray reran (their worker or node died)

    @property
    def scenes_per_minute(self) -> float:
        return 60.0 * self.rendered / self.seconds if self.seconds > 0 else 0.0


def finished_scenes(out_dir: str | os.PathLike, count: int) -> set[int]:
    """Indices of the scene files present in a dataset folder (temporary files ignored)."""
    folder = Path(out_dir) / SCENES_DIR
    if not folder.is_dir():
        return set()
    done = set()
    for p in folder.iterdir():
        name = p.name
        if name.startswith("scene_") and name.endswith(".exr") and len(name) == len("scene_000000.exr"):
            try:
                k = int(name[6:12])
            except ValueError:
                continue
            if 0 <= k < count and p.is_file() and p.stat().st_size > 0:
                done.add(k)
    return done


def _remove_temporaries(out_dir: Path) -> None:
    """Remove what killed writers left: scene temporaries (``.scene_*`` in
    ``scenes/``, unless a live writer holds one) and the manifest's."""
    remove_stale_temporaries(out_dir / SCENES_DIR, pattern=r"\.scene_.*")
    remove_stale_temporaries(out_dir)


@contextlib.contextmanager
def _sigint_blocked():
    """Block SIGINT in this thread for the block's duration.

    Worker processes started meanwhile inherit the blocked signal, so a
    Ctrl-C sent to the whole process group while they import cannot
    interrupt them (their initializer then ignores it); a Ctrl-C to this
    process is delivered when the block ends.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore Ctrl-C for the block's duration (in the main thread), so a second one cannot cut a cleanup short."""
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _stop_workers(pool: ProcessPoolExecutor, out_dir: Path, timeout: float = 5.0) -> None:
    """Kill the pool's processes now and remove the temporary files they leave.

    A scene being rendered or written is lost whole, never half (its file is
    written to a temporary name and renamed).  The futures are left to the
    pool, which fails the running ones and cancels the rest (cancelling them
    here as well races with that and makes it raise in its thread).
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        with contextlib.suppress(OSError, ValueError, AttributeError):   # already gone / closed
            proc.terminate()
    deadline = time.monotonic() + timeout
    for proc in procs:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    if manager is not None:
        manager.join(max(0.0, deadline - time.monotonic()) + 1.0)
    _remove_temporaries(out_dir)


def _progress(total: int, initial: int, quiet: bool):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit="scene", disable=quiet, file=sys.stderr,
                dynamic_ncols=True, smoothing=0.1)


def generate(plan: DatasetPlan, *, workers: int = 1, indices=None, quiet: bool = True,
             log=None, executor=None) -> RunResult:
    """Render the missing scenes of a planned dataset.

    Parameters
    ----------
    plan : DatasetPlan (from :func:`plan_dataset`).
    workers : int
        Worker processes (1: render in this process).
    indices : iterable of int, optional
        Render only these scene indices (the rest stay missing; the
        kill-and-resume check uses this).
    quiet : bool
        No progress bar.
    log : callable(str), optional
        Receives one-line messages (defaults to stderr unless quiet).
    executor : datagen.executor.ExecutorSpec, optional
        Where the scenes are rendered: ``kind`` ``local`` (the default: this
        host, ``workers`` processes) or ``ray`` (one Ray task per scene; the
        tasks return the scene's bytes and this process writes them); its
        ``shard`` keeps only the scenes of one shard.

    Returns
    -------
    RunResult

    Raises
    ------
    Interrupted
        (a KeyboardInterrupt) on Ctrl-C, or on SIGTERM under
        :func:`app.cli.main` (whose handler raises a KeyboardInterrupt, kept
        as the context), within a few seconds: the workers
        are stopped, the scenes being rendered are dropped, no temporary
        file is left; finished scenes are kept, and the same run again
        renders the rest.
    renderer.folder_lock.FolderLockedError
        (an InputError) another run is writing into the same folder: the
        folder's lock (:func:`renderer.folder_lock.folder_lock`) is held for
        the whole run.
    """
    from .executor import ExecutorSpec
    spec = (executor or ExecutorSpec()).validate()
    try:
        lock = acquire_folder_lock(plan.out_dir, f"neucomp datagen --executor {spec.kind}")
    except FolderLockedError as exc:
        path = Path(plan.out_dir) / LOCK_NAME
        raise FolderLockedError(f"{exc} [lock: {path}]", exc.folder, exc.holder) from None
    try:
        return _generate_locked(plan, workers=workers, indices=indices, quiet=quiet, log=log, spec=spec)
    finally:
        lock.release()


def _rendered_on(previous: dict | None, done: set[int]) -> dict[str, set[int]]:
    """The hosts that rendered the scenes present, as a previous run's manifest records them."""
    record: dict[str, set[int]] = {}
    if previous:
        for host, items in (previous.get("rendered_on") or {}).items():
            with contextlib.suppress(TypeError, ValueError):
                kept = {int(k) for k in items} & done
                if kept:
                    record[str(host)] = kept
    return record


def _generate_locked(plan: DatasetPlan, *, workers: int, indices, quiet: bool, log, spec) -> RunResult:
    if log is None:
        log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr))
    out = Path(plan.out_dir)
    count = plan.settings.count
    (out / SCENES_DIR).mkdir(parents=True, exist_ok=True)
    _remove_temporaries(out)
    previous = None
    with contextlib.suppress(InputError):
        previous = read_manifest(out)
    done = finished_scenes(out, count)
    hosts = _rendered_on(previous, done)
    manifest = plan.manifest()
    if spec.shard is not None:
        manifest["shard"] = {"index": spec.shard.index, "count": spec.shard.count}

    this_host = socket.gethostname()
    run_todo: set[int] = set()

    def save_manifest(final: bool = False) -> None:
        present = finished_scenes(out, count) if final else None
        if present is not None:
            manifest["complete"] = len(present) == count
            if spec.shard is not None:
                manifest["shard"]["complete"] = all(k in present for k in spec.shard.select(range(count)))
            if spec.kind == "local":
                # Scenes this run's workers wrote whose completion it never heard of (a Ctrl-C
                # in between): rendered here all the same.
                recorded = set().union(*hosts.values()) if hosts else set()
                extra = (present & run_todo) - recorded
                if extra:
                    hosts.setdefault(this_host, set()).update(extra)
        manifest["rendered_on"] = {h: sorted(v) for h, v in sorted(hosts.items())}
        _write_manifest(out, manifest)

    save_manifest()
    wanted = range(count) if indices is None else sorted({int(k) for k in indices if 0 <= int(k) < count})
    if spec.shard is not None:
        wanted = spec.shard.select(wanted)
    todo = [k for k in wanted if k not in done]
    run_todo.update(todo)
    if done:
        log(f"resuming: {len(done)} of {count} scenes already in {out / SCENES_DIR}")
    t0 = time.perf_counter()
    rendered = 0
    disk_full = False
    bar = _progress(count, len(done), quiet)
    saved_at = time.monotonic()
    ray_figures: dict = {}

    def tick(k: int | None = None, host: str | None = None, stats: dict | None = None):
        nonlocal rendered, saved_at
        if k is not None:
            rendered += 1
            hosts.setdefault(host or this_host, set()).add(int(k))
            bar.update(1)
        dt = time.perf_counter() - t0
        if dt > 0:
            note = f"{60.0 * rendered / dt:.2f} scenes/min"
            if stats is not None:
                note += (f", {stats['nodes']} node(s) {stats['cpus']:g} CPUs alive, "
                         f"{stats['running']} in flight, {stats['retries']} retries")
            bar.set_postfix_str(note, refresh=k is None)
        if k is not None and time.monotonic() - saved_at > MANIFEST_SAVE_SECONDS:
            saved_at = time.monotonic()
            save_manifest()

    with watching() as ctrl_c:
        try:
            if spec.kind == "ray":
                disk_full = _render_on_ray(plan, todo, spec, out, tick, ctrl_c, log, ray_figures)
            elif workers <= 1 or len(todo) <= 1:
                for k in todo:
                    ctrl_c.check()
                    try:
                        _ds.write_scene(plan, k)
                    except DiskFullError as exc:
                        log(str(exc))
                        disk_full = True
                        break
                    tick(k)
            else:
                import multiprocessing as mp
                ctx = mp.get_context("spawn")
                pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                           initargs=(plan, os.getpid()), max_tasks_per_child=TASKS_PER_WORKER)
                try:
                    with _sigint_blocked():     # the workers start here
                        pending = {pool.submit(_worker_scene, k) for k in todo}
                    while pending and not disk_full:
                        finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                        ctrl_c.check()
                        for fut in finished:
                            exc = fut.exception()
                            if exc is None:
                                tick(fut.result())
                            elif isinstance(exc, DiskFullError):
                                if not disk_full:
                                    log(str(exc))
                                disk_full = True
                            else:
                                raise exc
                    if disk_full:
                        # The other workers' scenes cannot be written either: stop them now.
                        _stop_workers(pool, out)
                        for f in pending:
                            if f.done() and not f.cancelled() and f.exception() is None:
                                tick(f.result())
                    else:
                        pool.shutdown(wait=True)
                except BaseException:
                    with _sigint_ignored():
                        _stop_workers(pool, out)
                    raise
        except KeyboardInterrupt:
            with _sigint_ignored(), contextlib.suppress(NeucompError, OSError):
                save_manifest(final=True)        # the hosts of the scenes kept
            raise Interrupted(len(finished_scenes(out, count)), count) from None
        finally:
            bar.close()
    done = finished_scenes(out, count)
    try:
        save_manifest(final=True)
    except DiskFullError as exc:
        log(str(exc))
        disk_full = True
    return RunResult(len(done), rendered, count, time.perf_counter() - t0, disk_full,
                     retries=int(ray_figures.get("retries", 0)))


def _render_on_ray(plan: DatasetPlan, todo: list[int], spec, out: Path, tick, ctrl_c, log, figures: dict) -> bool:
    """Render ``todo`` as Ray tasks (:func:`scene_bytes`) and write each result here; returns disk_full.

    Ray reruns a task whose worker or node died (``spec.retries``); a
    result is written once, atomically, by this process alone.
    """
    from dataclasses import replace

    from .executor import RayTasks
    if not todo:
        return False
    shared = replace(plan, nthreads=max(1, int(spec.num_cpus)))
    with RayTasks(spec, scene_bytes, shared, log=log) as tasks:
        try:
            return _ray_loop(tasks, todo, spec, out, tick, ctrl_c, log)
        finally:
            figures.update(tasks.stats())


def _ray_loop(tasks, todo, spec, out, tick, ctrl_c, log) -> bool:
    s = tasks.stats()
    log(f"Ray: {s['nodes']} node(s), {s['cpus']:g} CPUs; {len(todo)} scenes to render, "
        f"{spec.num_cpus:g} CPU(s) per scene")
    for item in tasks.run(todo):
        ctrl_c.check()
        if item is None:
            tick(stats=tasks.stats())
            continue
        try:
            _write_scene_bytes(out, item.key, item.value)
        except DiskFullError as exc:
            log(str(exc))
            return True
        tick(item.key, item.host, tasks.stats())
    return False
