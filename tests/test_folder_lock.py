"""One writer per output folder (issue 20 item 6): renderer.folder_lock and
its use by ``neucomp datagen``."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from renderer.errors import InputError
from renderer.folder_lock import LOCK_NAME, FolderLockedError, acquire_folder_lock, folder_lock

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="flock")


def test_second_taker_in_another_thread_is_refused_with_the_message(tmp_path):
    out = tmp_path / "ds"
    errors = []
    with folder_lock(out, "neucomp datagen") as lock:
        assert (out / LOCK_NAME).exists() and lock.acquired <= time.time()

        def second():
            try:
                with folder_lock(out, "neucomp datagen"):
                    pass
            except FolderLockedError as exc:
                errors.append(exc)
        t = threading.Thread(target=second)
        t.start()
        t.join()
    assert len(errors) == 1
    msg = str(errors[0])
    assert str(out) in msg and "in use by another run" in msg and "neucomp datagen" in msg
    assert isinstance(errors[0], InputError)
    assert not (out / LOCK_NAME).exists()                  # released: the lock file is gone
    with folder_lock(out):                                 # and can be taken again
        pass


def test_lock_held_by_another_process_refuses_and_a_killed_holder_does_not_block(tmp_path):
    out = tmp_path / "ds"
    ready = tmp_path / "ready"
    code = ("import time, sys\n"
            "from renderer.folder_lock import acquire_folder_lock\n"
            f"lock = acquire_folder_lock({str(out)!r}, 'neucomp datagen')\n"
            f"open({str(ready)!r}, 'w').write('1')\n"
            "time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        with pytest.raises(FolderLockedError, match=rf"pid {proc.pid}, neucomp datagen") as info:
            acquire_folder_lock(out)
        assert info.value.folder == out
        proc.kill()                                        # SIGKILL: no clean-up runs
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert (out / LOCK_NAME).exists()                      # the stale lock file is left ...
    lock = acquire_folder_lock(out)                        # ... and does not block
    try:
        assert f"pid {os.getpid()}" in (out / LOCK_NAME).read_text()
    finally:
        lock.release()
    lock.release()                                         # idempotent
    assert not (out / LOCK_NAME).exists()


def test_many_threads_racing_exactly_one_wins(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    barrier = threading.Barrier(8)
    held, refused = [], []
    release = threading.Event()

    def take():
        barrier.wait()
        try:
            lock = acquire_folder_lock(out)
        except FolderLockedError:
            refused.append(1)
            return
        held.append(lock)
        release.wait(10)
        lock.release()

    threads = [threading.Thread(target=take) for _ in range(8)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 10
    while len(held) + len(refused) < 8 and time.monotonic() < deadline:
        time.sleep(0.01)
    release.set()
    for t in threads:
        t.join()
    assert len(held) == 1 and len(refused) == 7


def test_unwritable_place_is_an_input_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="cannot create the output folder"):
        acquire_folder_lock(blocker / "ds")


def test_second_datagen_on_the_same_folder_is_refused(tmp_path):
    from datagen.dataset import DatasetSettings, generate, plan_dataset

    out = tmp_path / "ds"
    plan = plan_dataset(DatasetSettings(count=1, res=8, spp=1, seed=3, max_bounces=1, builtin=False), out)
    with folder_lock(out, "neucomp datagen"):              # the first run, still writing
        with pytest.raises(FolderLockedError, match=r"ds is in use by another run \(pid \d+, neucomp datagen"):
            generate(plan, quiet=True)
        assert not (out / "scenes").exists()                # refused before writing anything
    stale = out / "scenes" / ".scene_000000.exr.tmp-abcdefgh.exr"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"")                                  # a killed run's temporary
    result = generate(plan, quiet=True)
    assert result.done == 1 and not stale.exists()
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "scenes"]   # no lock file left
