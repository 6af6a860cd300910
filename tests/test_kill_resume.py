"""Stop and resume, on real ``neucomp`` processes (issue 20 item 7).

``neucomp datagen`` and ``neucomp train`` are killed (SIGKILL) and terminated
(SIGTERM) at seeded random points and resumed with the same command; what
they end with is byte for byte (datagen) or tensor for tensor (train) what an
uninterrupted run writes.  A terminated run stops within seconds with status
143 and a message, its workers gone and no temporary file left; a parent
killed outright takes its worker processes with it (PR_SET_PDEATHSIG); the
trained run exports to an ONNX file that onnx and onnxruntime accept.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="reads /proc; PR_SET_PDEATHSIG is Linux's")

REPO = Path(__file__).resolve().parents[1]
MAIN = "import sys; from app.cli import main; sys.exit(main(sys.argv[1:]))"
#: one seed for every random kill point of this module.
SEED = 2007
COUNT = 6
DATAGEN = ["datagen", "--count", str(COUNT), "--res", "16", "--spp", "4", "--seed", "7", "--bounces", "2",
           "--no-builtin-maps", "-q"]
#: the slowest a stopped run may take to exit (s).
STOP_SECONDS = 5.0
#: how long a killed parent's workers may outlive it (s).  A worker still importing its
#: modules when the parent dies ends when its initializer runs (die_with_parent sees the
#: new parent): seconds on a busy 2-core machine running two test workers.
ORPHAN_SECONDS = 30.0
TERMINATED_LINE = re.compile(r"neucomp datagen: terminated \(SIGTERM\); (\d+) of 6 scenes are done and kept; "
                             r"run the same command again to resume")


# ----------------------------------------------------------------- helpers

def _env() -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", MAIN, *argv], cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _stat(pid: int) -> list[str] | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _running(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] not in ("Z", "X")


def _workers(pid: int) -> list[int]:
    """The live worker processes (multiprocessing's spawned children) of ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        st = _stat(int(entry.name))
        if st is None or int(st[1]) != pid or not _running(int(entry.name)):
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmdline:
            found.append(int(entry.name))
    return found


def _wait_for(condition, proc: subprocess.Popen, what: str, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if proc.poll() is not None or time.monotonic() > deadline:
            _kill(proc)
            out, err = proc.communicate()
            pytest.fail(f"neucomp ended or hung before {what} (status {proc.returncode}): {out} {err}")
        time.sleep(0.02)


def _kill(proc: subprocess.Popen, workers: list[int] = ()) -> None:
    """Clean up after a failed check: the run's group while it lives, and its known workers."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for pid in workers:
        if _running(pid):
            os.kill(pid, signal.SIGKILL)


def _gone_within(pids: list[int], seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while any(_running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return [p for p in pids if _running(p)]


def _dot_files(*folders: Path) -> list[str]:
    """Temporaries and lock files: every name starting with a dot."""
    return sorted(str(p) for f in folders if f.is_dir() for p in f.iterdir() if p.name.startswith("."))


def _scenes(out: Path) -> set[str]:
    folder = out / "scenes"
    return {p.name for p in folder.glob("scene_*.exr")} if folder.is_dir() else set()


def _sha256(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


# ----------------------------------------------------------------- datagen

@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The dataset of DATAGEN, rendered without interruption (one process)."""
    out = tmp_path_factory.mktemp("uninterrupted") / "ds"
    assert main([*DATAGEN, "--out", str(out), "--workers", "1"]) == 0
    return out


@pytest.mark.slow
def test_datagen_killed_and_terminated_at_random_points_resumes_to_the_same_bytes(reference, tmp_path):
    rng = random.Random(SEED)
    out = tmp_path / "ds"
    argv = [*DATAGEN, "--out", str(out), "--workers", "2"]
    ref = _sha256(reference / "scenes")

    # 1. SIGKILL of the parent while its workers render: they die with it.
    proc, workers = _start(argv), []
    try:
        target = rng.randint(0, 1)
        _wait_for(lambda: _workers(proc.pid) and len(_scenes(out)) >= target, proc, "its workers started")
        time.sleep(rng.uniform(0.0, 0.4))
        workers = _workers(proc.pid)
        assert proc.poll() is None and workers, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
        # (not communicate(): orphans would hold its pipes open, and it would hang)
        orphans = _gone_within(workers, ORPHAN_SECONDS)
        assert not orphans, f"worker processes {orphans} outlived their SIGKILLed parent"
    finally:
        _kill(proc, workers)
        proc.stdout.close()
        proc.stderr.close()
    kept = _scenes(out)
    assert len(kept) < COUNT
    for name in kept:                          # what a killed run keeps is whole and right
        assert _sha256(out / "scenes")[name] == ref[name], name
    # What a worker killed in the middle of writing a scene leaves.
    (out / "scenes" / ".scene_000005.exr.tmp-k1ll3d00.exr").write_bytes(b"\x76\x2f\x31\x01 half a file")

    # 2. The same command, terminated (SIGTERM) part way: like Ctrl-C, exit 143.
    proc, workers = _start(argv), []
    try:
        before = len(kept)
        target = before + rng.randint(0, 1)
        _wait_for(lambda: _workers(proc.pid) and len(_scenes(out)) >= target, proc, "its workers started")
        time.sleep(rng.uniform(0.0, 0.4))
        workers = _workers(proc.pid)
        assert proc.poll() is None and workers, "the run ended before it could be terminated"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail("SIGTERM did not stop neucomp datagen")
        elapsed = time.monotonic() - t0
        assert proc.returncode == 143, err
        assert elapsed < STOP_SECONDS, elapsed
        left = _gone_within(workers, ORPHAN_SECONDS)
        assert not left, f"worker processes {left} outlived a terminated neucomp datagen"
    finally:
        _kill(proc, workers)
    lines = err.strip().splitlines()
    match = TERMINATED_LINE.fullmatch(lines[-1]) if lines else None
    assert match, err
    kept = _scenes(out)
    assert int(match.group(1)) == len(kept) < COUNT
    assert _dot_files(out, out / "scenes") == []       # temporaries (the planted one too) and the lock removed
    for name in kept:
        assert _sha256(out / "scenes")[name] == ref[name], name

    # 3. The same command again finishes the dataset: the files of the uninterrupted run.
    assert main(argv) == 0
    assert _sha256(out / "scenes") == ref
    mine, theirs = (json.loads((d / "manifest.json").read_text()) for d in (out, reference))
    assert mine["scenes"] == theirs["scenes"] and mine["complete"] is theirs["complete"] is True
    assert _dot_files(out, out / "scenes") == []


# ------------------------------------------------------------------- train

@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A 4-scene, 16-px dataset (2 train, 1 val, 1 test), decoded once into its cache."""
    from test_nets_support import make_tiny_dataset

    from nets.dataset import open_split
    folder = tmp_path_factory.mktemp("tiny")
    make_tiny_dataset(folder, count=4, split=(2, 1, 1), size=16)
    for split in ("train", "val"):
        open_split(folder, split, progress=False)
    return folder


def _train_argv(data: Path, run: Path) -> list[str]:
    # A validation (and so a checkpoint) every epoch of 2 steps; 40 steps.
    return ["train", "--data", str(data), "--stage", "light", "--out", str(run), "--max-steps", "40",
            "--batch-size", "1", "--checkpoint-every", "2", "--lr", "1e-3", "--seed", "3", "--threads", "1", "-q"]


def _weights(run: Path) -> dict:
    from nets.train import CHECKPOINT_NAME, load_checkpoint
    return load_checkpoint(run / CHECKPOINT_NAME)


@pytest.mark.slow
def test_train_terminated_and_killed_resumes_to_the_same_weights_and_exports(tiny, tmp_path):
    import onnx
    import onnxruntime as ort
    import torch

    from nets.dataset import cache_folder
    from nets.train import CHECKPOINT_NAME, read_log

    rng = random.Random(SEED + 1)
    full, run = tmp_path / "full", tmp_path / "run"
    assert main(_train_argv(tiny, full)) == 0
    ckpt_path = run / CHECKPOINT_NAME

    # 1. SIGTERM at a random point after the first checkpoint: exit 143 at once, no temporary left.
    proc = _start(_train_argv(tiny, run))
    try:
        _wait_for(ckpt_path.exists, proc, "its first checkpoint")
        time.sleep(rng.uniform(0.0, 1.5))
        assert proc.poll() is None, "training ended before it could be terminated"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail("SIGTERM did not stop neucomp train")
        elapsed = time.monotonic() - t0
    finally:
        _kill(proc)
    assert proc.returncode == 143, err
    assert elapsed < STOP_SECONDS, elapsed
    assert err.strip().splitlines()[-1] == "neucomp train: terminated (SIGTERM); finished work is kept"
    assert _dot_files(run) == []
    stopped = _weights(run)["current"]
    assert stopped["stage"] == "light" and 2 <= stopped["step"] < 40

    # 2. Resumed with the same command and --resume, then SIGKILLed after a checkpoint of its own.
    first = ckpt_path.stat().st_mtime_ns
    proc = _start([*_train_argv(tiny, run), "--resume"])
    try:
        _wait_for(lambda: ckpt_path.stat().st_mtime_ns != first, proc, "a checkpoint of the resumed run")
        time.sleep(rng.uniform(0.0, 0.5))
        assert proc.poll() is None, "training ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        _kill(proc)
        proc.stdout.close()
        proc.stderr.close()
    # The resumed run checkpointed past where the first stopped; on a fast machine (40 steps
    # take about a second) it may have finished the stage before the kill landed
    after = _weights(run)
    assert (after["current"] is None and after["done"] == ["light"]) or after["current"]["step"] > stopped["step"], \
        after["current"]
    # What SIGKILL leaves when it lands in torch.save and in decoding the dataset's cache.
    (run / f".{CHECKPOINT_NAME}.tmp-k1ll3d00.pt").write_bytes(b"PK\x03\x04 half a checkpoint")
    stale_cache = cache_folder(tiny) / ".train.npy.tmp-k1ll3d00.npy"
    stale_cache.write_bytes(b"\x93NUMPY half an array")

    # 3. The same command with --resume again: the weights of the uninterrupted run.
    assert main([*_train_argv(tiny, run), "--resume"]) == 0
    a, b = _weights(full), _weights(run)
    assert a["done"] == b["done"] == ["light"] and b["current"] is None
    assert a["nets"].keys() == b["nets"].keys()
    for name, tensor in a["nets"].items():
        assert torch.equal(tensor, b["nets"][name]), name
    assert _dot_files(run) == [] and not stale_cache.exists()
    logged = [int(r["step"]) for r in read_log(run / "log.csv") if r["train_loss"]]
    assert logged == [int(r["step"]) for r in read_log(full / "log.csv") if r["train_loss"]]

    # 4. It exports to an ONNX file that onnx's checker accepts and onnxruntime loads.
    models = tmp_path / "models"
    assert main(["export", str(run), "--out", str(models), "--nets", "light"]) == 0
    path = models / "light.onnx"
    onnx.checker.check_model(str(path), full_check=True)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert session.get_inputs() and session.get_outputs()


def test_a_kill_between_the_log_and_the_checkpoint_loses_no_log_row(tiny, tmp_path, monkeypatch):
    """Every step's row is in the log after a resume, whichever of the two files the kill came between."""
    from nets.train import TrainSettings, _Log, read_log, train

    class Kill(BaseException):
        pass

    real_flush, calls = _Log.flush, []

    def flush_killed_the_second_time(self):
        calls.append(1)
        if len(calls) == 2:
            raise Kill
        real_flush(self)

    kw = dict(data=str(tiny), stage="light", out=str(tmp_path / "run"), progress=False, max_steps=8,
              batch_size=1, checkpoint_every=2, val_every=100, log_every=1, threads=1)
    monkeypatch.setattr(_Log, "flush", flush_killed_the_second_time)
    with pytest.raises(Kill):
        train(TrainSettings(**kw))
    monkeypatch.setattr(_Log, "flush", real_flush)
    train(TrainSettings(**kw, resume=True))
    assert [int(r["step"]) for r in read_log(tmp_path / "run" / "log.csv") if r["train_loss"]] == list(range(1, 9))


def test_one_training_per_run_folder(tiny, tmp_path):
    from renderer.folder_lock import FolderLockedError, folder_lock

    from nets.train import TrainSettings, train
    run = tmp_path / "run"
    with folder_lock(run, "another neucomp train"):
        with pytest.raises(FolderLockedError, match="another neucomp train"):
            train(TrainSettings(data=str(tiny), stage="light", out=str(run), progress=False, max_steps=1))
    assert not (run / "checkpoint.pt").exists()
