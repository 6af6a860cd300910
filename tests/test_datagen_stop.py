"""Stopping ``neucomp datagen`` part way: Ctrl-C and a full disk, with worker
processes, checked on a real ``neucomp`` process and by resuming to the files
of an uninterrupted run."""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from datagen import cli

pytestmark = [pytest.mark.skipif(sys.platform != "linux", reason="reads /proc and signals a process group"),
              pytest.mark.slow]     # each test renders and resumes datasets in subprocesses (3-25 s)

REPO = Path(__file__).resolve().parents[1]
COUNT = 6
ARGS = ["--count", str(COUNT), "--res", "16", "--spp", "2", "--seed", "5", "--bounces", "2", "--no-builtin-maps",
        "-q"]
MAIN = "import sys; from app.cli import main; sys.exit(main(sys.argv[1:]))"
# An os.write for which the writes of scene 2's temporary file fail as on a full disk.
FULL_DISK_WRITE = '''
import errno, os
_write = os.write
def _full_for_scene_2(fd, data):
    try:
        name = os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
    except OSError:
        name = ""
    if name.startswith(".scene_000002.exr."):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return _write(fd, data)
'''


def _parser():
    p = argparse.ArgumentParser(prog="neucomp")
    cli.add_arguments(p.add_subparsers(dest="command"))
    return p


def files(out):
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The dataset of ARGS, rendered without interruption."""
    out = tmp_path_factory.mktemp("uninterrupted") / "ds"
    assert cli.run(_parser().parse_args(["datagen", *ARGS, "--out", str(out), "--workers", "1"])) == 0
    return out


def _start(out, env=None):
    # A session of its own: its process group is what a terminal's Ctrl-C reaches.
    return subprocess.Popen([sys.executable, "-c", MAIN, "datagen", *ARGS, "--out", str(out), "--workers", "2"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_for(condition, proc, seconds=120.0):
    deadline = time.monotonic() + seconds
    while not condition():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"neucomp ended or hung first: {proc.communicate()}")
        time.sleep(0.02)


def test_ctrl_c_stops_the_workers_at_once_and_the_same_command_resumes(reference, tmp_path):
    out = tmp_path / "ds"
    proc = _start(out)
    _wait_for(lambda: any((out / "scenes").glob("scene_*.exr")) if (out / "scenes").is_dir() else False, proc)
    workers = _children(proc.pid)
    # What a worker killed while writing leaves behind.
    (out / "scenes" / ".scene_000005.exr.k1ll3d.exr").write_bytes(b"\x76\x2f\x31\x01 half a file")
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("Ctrl-C did not stop neucomp datagen")
    elapsed = time.monotonic() - t0
    print(f"Ctrl-C to exit: {elapsed:.2f} s")     # a figure, not a check (the 60 s above is the hang guard)
    assert proc.returncode == 130, err
    done = sorted(p.name for p in (out / "scenes").iterdir())
    assert all(name.startswith("scene_") for name in done), done      # no temporary file left
    assert 1 <= len(done) < COUNT
    message = (f"neucomp datagen: interrupted; {len(done)} of {COUNT} scenes are done and kept; "
               "run the same command again to resume")
    assert err.splitlines() == [message]
    deadline = time.monotonic() + 5.0
    while any(_running(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in workers if _running(pid)], "worker processes outlived neucomp"
    for name in done:       # what was kept is what an uninterrupted run writes
        assert (out / "scenes" / name).read_bytes() == (reference / "scenes" / name).read_bytes()

    assert cli.run(_parser().parse_args(["datagen", *ARGS, "--out", str(out), "--workers", "2"])) == 0
    assert files(out) == files(reference)


def test_full_disk_in_a_worker_stops_the_run_and_keeps_finished_scenes(reference, tmp_path):
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(FULL_DISK_WRITE + "os.write = _full_for_scene_2\n")  # every process
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")])))
    out = tmp_path / "ds"
    proc = _start(out, env)
    try:
        _, err = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("neucomp datagen did not stop on a full disk")
    assert proc.returncode == 1, err
    assert "the disk is full" in err and "Free some space and run the same command to resume" in err
    done = sorted(p.name for p in (out / "scenes").iterdir())
    assert all(name.startswith("scene_") for name in done), done
    assert "scene_000002.exr" not in done
    assert f"{len(done)} of {COUNT} scenes are finished and kept" in err
    assert json.loads((out / "manifest.json").read_text())["complete"] is False

    assert cli.run(_parser().parse_args(["datagen", *ARGS, "--out", str(out), "--workers", "1"])) == 0
    assert files(out) == files(reference)


def test_full_disk_from_the_system_write_is_reported_as_such(reference, tmp_path, monkeypatch, capsys):
    """ENOSPC from the operating system's write (not from a stand-in writer) stops a one-process run."""
    (tmp_path / "full_disk.py").write_text(FULL_DISK_WRITE)
    spec = importlib.util.spec_from_file_location("full_disk", tmp_path / "full_disk.py")
    full_disk = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(full_disk)
    monkeypatch.setattr(os, "write", full_disk._full_for_scene_2)
    out = tmp_path / "ds"
    argv = ["datagen", *ARGS, "--out", str(out), "--workers", "1"]
    assert cli.run(_parser().parse_args(argv)) == 1
    err = capsys.readouterr().err
    assert "disk is full" in err and f"2 of {COUNT} scenes" in err
    assert sorted(p.name for p in (out / "scenes").iterdir()) == ["scene_000000.exr", "scene_000001.exr"]
    monkeypatch.undo()
    assert cli.run(_parser().parse_args(argv)) == 0
    assert files(out) == files(reference)
