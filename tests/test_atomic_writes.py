"""renderer.atomic (issue 20 items 6, 7): no umask changes at write time,
modes as a plain open() gives, temporaries of killed writers removed, live
ones never."""
from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from renderer import atomic
from renderer.atomic import (atomic_path, atomic_write_bytes, atomic_write_text, is_temporary_name,
                             remove_stale_temporaries, temporary_name)

REPO = Path(__file__).resolve().parents[1]
posix = pytest.mark.skipif(sys.platform == "win32", reason="POSIX modes and flock")


@pytest.fixture
def umask_forbidden(monkeypatch):
    def no_umask(*a):
        raise AssertionError("os.umask called at write time")
    monkeypatch.setattr(os, "umask", no_umask)


def test_write_replace_and_no_temporary_left(tmp_path, umask_forbidden):
    p = tmp_path / "a.json"
    atomic_write_text(p, "one")
    atomic_write_bytes(p, b"two")
    assert p.read_bytes() == b"two"
    assert [f.name for f in tmp_path.iterdir()] == ["a.json"]


def test_failed_block_keeps_the_old_file(tmp_path, umask_forbidden):
    p = tmp_path / "a.bin"
    atomic_write_bytes(p, b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("boom")
    assert p.read_bytes() == b"old"
    assert [f.name for f in tmp_path.iterdir()] == ["a.bin"]


def test_temporary_keeps_the_final_suffix_and_is_recognised(tmp_path):
    with atomic_path(tmp_path / "pic.png") as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp.name.startswith(".pic.png.tmp-")
        assert is_temporary_name(tmp.name)
        tmp.write_bytes(b"x")
    with atomic_path(tmp_path / "pic.png", suffix=".part") as tmp:
        assert tmp.suffix == ".part" and is_temporary_name(tmp.name)
        tmp.write_bytes(b"x")


def test_names_recognised_as_temporaries():
    assert is_temporary_name(temporary_name("checkpoint.pt"))
    assert is_temporary_name(".checkpoint.pt.k3j4h5g6.pt")         # the earlier mkstemp naming
    for name in ["checkpoint.pt", ".checkpoint.pt", ".bashrc", ".config.abcdefgh", ".a.pt.abc.pt",
                 ".neucomp.lock", "manifest.json"]:
        assert not is_temporary_name(name), name


@posix
@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_mode_is_what_a_plain_open_gives(tmp_path, mask):
    old = os.umask(mask)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        with open(tmp_path / "plain.txt", "w") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o666 & ~mask
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode)


@posix
def test_threads_write_without_touching_the_umask(tmp_path, umask_forbidden):
    errors = []

    def work(i):
        try:
            for j in range(20):
                atomic_write_bytes(tmp_path / f"f{i}.bin", bytes([i, j]) * 100)
                with atomic_path(tmp_path / f"g{i}.bin") as tmp:
                    with open(tmp, "wb") as fh:
                        fh.write(b"y" * j)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([f"f{i}.bin" for i in range(8)] + [f"g{i}.bin" for i in range(8)])
    plain = tmp_path.parent / f"{tmp_path.name}_plain.txt"
    with open(plain, "w") as fh:           # the mode open() gives under the current umask
        fh.write("x")
    modes = {stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == {stat.S_IMODE(plain.stat().st_mode)}


# ----------------------------------------------------------- stale temporaries
@posix
def test_stale_temporaries_removed_live_and_other_files_kept(tmp_path):
    stale = tmp_path / temporary_name("checkpoint.pt")
    stale.write_bytes(b"")                                    # what a SIGKILL mid-write leaves
    legacy = tmp_path / ".checkpoint.pt.k3j4h5g6.pt"
    legacy.write_bytes(b"")
    keep = [tmp_path / "checkpoint.pt", tmp_path / ".hidden", tmp_path / "log.csv", tmp_path / ".x.abcdefgh"]
    for p in keep:
        p.write_text("user data")
    (tmp_path / "sub").mkdir()
    nested = tmp_path / "sub" / temporary_name("a.pt")
    nested.write_bytes(b"")
    with atomic_path(tmp_path / "live.pt") as live:
        live.write_bytes(b"in flight")
        removed = remove_stale_temporaries(tmp_path)
        assert live.exists()                                  # held by a live writer
    assert sorted(removed) == sorted([stale, legacy])
    assert not stale.exists() and not legacy.exists()
    assert all(p.exists() for p in keep) and nested.exists()
    assert (tmp_path / "live.pt").read_bytes() == b"in flight"


@posix
def test_stale_temporaries_pattern_and_age(tmp_path):
    old = tmp_path / ".scene_000001.exr.x1y2.exr"
    old.write_bytes(b"half")
    os.utime(old, (time.time() - 100, time.time() - 100))
    young = tmp_path / ".scene_000002.exr.k1ll3d.exr"
    young.write_bytes(b"half")
    other = tmp_path / ".other"
    other.write_bytes(b"")
    assert remove_stale_temporaries(tmp_path, pattern=r"\.scene_.*", older_than=time.time() - 10) == [old]
    assert remove_stale_temporaries(tmp_path, pattern=r"\.scene_.*") == [young]
    assert other.exists()
    assert remove_stale_temporaries(tmp_path / "absent") == []


@posix
def test_temporary_of_a_killed_writer_is_removed_on_resume(tmp_path):
    """A writer SIGKILLed inside atomic_path leaves its temporary; the next
    run's clean-up removes it (the kernel released the dead writer's lock)."""
    ready = tmp_path / "ready"
    code = (
        "import os, sys, time\n"
        "from renderer.atomic import atomic_path\n"
        f"with atomic_path({str(tmp_path / 'checkpoint.pt')!r}) as tmp:\n"
        f"    open({str(ready)!r}, 'w').write(tmp.name)\n"
        "    time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists() or not ready.read_text():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        tmp = tmp_path / ready.read_text()
        assert tmp.exists() and tmp.stat().st_size == 0
        assert remove_stale_temporaries(tmp_path) == []           # its writer is alive
        proc.kill()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert tmp.exists()
    assert remove_stale_temporaries(tmp_path) == [tmp]
    assert not (tmp_path / "checkpoint.pt").exists()


@posix
def test_a_cleaner_racing_the_creation_never_loses_a_write(tmp_path):
    stop = threading.Event()

    def cleaner():
        while not stop.is_set():
            remove_stale_temporaries(tmp_path)

    t = threading.Thread(target=cleaner)
    t.start()
    try:
        for j in range(200):
            atomic_write_bytes(tmp_path / "a.bin", str(j).encode())
    finally:
        stop.set()
        t.join()
    assert (tmp_path / "a.bin").read_bytes() == b"199"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_module_does_not_call_umask():
    assert "umask(" not in Path(atomic.__file__).read_text()
