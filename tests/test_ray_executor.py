"""``neucomp datagen --executor ray`` on a real local Ray cluster, ``--shard`` and ``datagen merge`` (issue 18).

A module fixture starts ``ray start --head`` on 127.0.0.1 with 2 CPUs
(:class:`datagen.ray_cluster.LocalRayHead`) and stops every process of it
afterwards, whatever happened.  The drivers are real ``neucomp datagen``
processes with ``--address`` and the cluster's token.  Everything they write
is compared byte for byte with the local executor's files of the same seed:
after a clean run, after a Ray worker is SIGKILLed in the middle of a scene
(Ray reruns its task), and after the driver itself is SIGKILLed and the same
command is run again (it resumes).  A second driver on a folder in use is
refused with the lock's name.  ``--shard I/N`` runs plus ``datagen merge``
give the same folder as one run.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from datagen import cli
from datagen.executor import EXECUTORS, ExecutorSpec, Shard, spec_from_args
from renderer.errors import InputError

REPO = Path(__file__).resolve().parents[1]
MAIN = "import sys; from app.cli import main; sys.exit(main(sys.argv[1:]))"
COUNT = 4
DATAGEN = ["datagen", "--count", str(COUNT), "--res", "16", "--spp", "16", "--seed", "23", "--bounces", "2",
           "--no-builtin-maps", "-q"]
TASK_TITLE = "ray::neucomp_task"

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")


def _env(extra: dict | None = None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1", RAY_USAGE_STATS_ENABLED="0")
    env.update(extra or {})
    return env


def _neucomp(argv, env=None, timeout=240) -> subprocess.CompletedProcess:
    """Run neucomp; the result also has the driver's ``pid`` (for :func:`_why`)."""
    with subprocess.Popen([sys.executable, "-c", MAIN, *argv], cwd=REPO, env=env or _env(), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    run = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    run.pid = proc.pid
    return run


def _driver(argv, cluster) -> subprocess.CompletedProcess:
    """A ``neucomp ... --executor ray`` driver on ``cluster``; run once more if a signal killed it.

    A driver killed by a signal is to be run again by the user: it resumes
    from the scenes already written (the killed-driver test below).  Ray's
    driver very rarely dies of SIGSEGV inside Ray (once in CI, stop 25, with
    nothing on stderr), so a crash is reported as a warning with Ray's log of
    it, and the command is run again; a second crash, or any other failure,
    fails the test.
    """
    run = _neucomp(argv, env=cluster.env(_env()))
    if run.returncode < 0:
        import warnings
        warnings.warn(f"the Ray driver died ({_why(run, cluster)}); running it again, as a user would",
                      stacklevel=2)
        run = _neucomp(argv, env=cluster.env(_env()))
    return run


def _why(run, cluster=None) -> str:
    """A failed driver's stderr and, on a cluster, the end of Ray's own log of it (a crash's stack is there)."""
    return f"exit {run.returncode}\nstderr: {run.stderr}\n" + (cluster.driver_log(run.pid) if cluster else "")


def _start(argv, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", MAIN, *argv], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stdout.close()
    proc.stderr.close()


def _scenes(out: Path) -> dict[str, bytes]:
    folder = out / "scenes"
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.is_dir() else {}


def _dot_files(out: Path) -> list[str]:
    return sorted(str(p) for f in (out, out / "scenes") if f.is_dir() for p in f.iterdir() if p.name.startswith("."))


def _wait_for(condition, proc: subprocess.Popen | None, what: str, seconds: float = 180.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if (proc is not None and proc.poll() is not None) or time.monotonic() > deadline:
            out, err = ("", "") if proc is None or proc.poll() is None else proc.communicate()
            pytest.fail(f"gave up waiting for {what} (driver status {proc and proc.poll()}): {out} {err}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """DATAGEN with the local executor (one process)."""
    out = tmp_path_factory.mktemp("local") / "ds"
    run = _neucomp([*DATAGEN, "--out", str(out), "--workers", "1"])
    assert run.returncode == 0, run.stderr
    assert len(_scenes(out)) == COUNT
    return out


@pytest.fixture(scope="module")
def cluster():
    """A real Ray head on the loopback interface with 2 CPUs; always stopped."""
    from datagen.ray_cluster import LocalRayHead
    head = LocalRayHead(num_cpus=2)
    with head:
        yield head
    assert head.left == [], f"processes of the Ray cluster outlived it: {head.left}"


def _ray_argv(cluster, out: Path) -> list[str]:
    return [*DATAGEN, "--out", str(out), "--executor", "ray", "--address", cluster.address]


# ------------------------------------------------------------------ fast

def test_executor_arguments_and_shards():
    p = argparse.ArgumentParser(prog="neucomp")
    cli.add_arguments(p.add_subparsers(dest="command"))
    args = p.parse_args(["datagen", "--count", "2", "--out", "x", "--executor", "ray", "--address", "auto",
                         "--num-cpus", "2", "--retries", "5", "--shard", "1/3"])
    spec = spec_from_args(args, workers=4)
    assert spec == ExecutorSpec("ray", "auto", 2.0, 5, 4, Shard(1, 3))
    assert spec_from_args(p.parse_args(["datagen", "--count", "2", "--out", "x"])).kind == "local" == EXECUTORS[0]
    assert Shard(1, 3).select(range(8)) == [1, 4, 7]
    assert sorted(k for i in range(3) for k in Shard(i, 3).select(range(10))) == list(range(10))
    for bad in ("3/3", "1", "a/b", "-1/2", "0/0"):
        with pytest.raises(InputError, match="--shard"):
            Shard.parse(bad)
    with pytest.raises(SystemExit):
        p.parse_args(["datagen", "--shard", "4/2"])
    with pytest.raises(InputError, match="--address"):
        ExecutorSpec("local", "auto").validate()


def test_an_address_where_no_ray_head_answers_is_refused_at_once(tmp_path, capsys):
    import socket
    with socket.socket() as s:          # a port that takes no connection
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = argparse.ArgumentParser(prog="neucomp")
    cli.add_arguments(p.add_subparsers(dest="command"))
    args = p.parse_args([*DATAGEN, "--out", str(tmp_path / "ds"), "--executor", "ray",
                         "--address", f"127.0.0.1:{port}"])
    assert cli.run(args) == 2
    assert f"--address 127.0.0.1:{port}: no Ray head answers there" in capsys.readouterr().err
    assert not (tmp_path / "ds" / "scenes").is_dir() or not any((tmp_path / "ds" / "scenes").iterdir())


def test_ray_is_not_imported_by_the_app_or_the_local_path():
    code = ("import sys, app.cli, datagen.cli, datagen.dataset, datagen.executor, nodes.batch; "
            "from app.cli import main; "
            "assert 'ray' not in sys.modules, 'ray imported at start'")
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=_env(), capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr


@pytest.mark.slow
def test_shards_and_merge_give_the_files_of_one_run(reference, tmp_path):
    ref = _scenes(reference)
    shards = []
    for i in range(2):
        out = tmp_path / f"shard{i}"
        run = _neucomp([*DATAGEN, "--out", str(out), "--workers", "1", "--shard", f"{i}/2"])
        assert run.returncode == 0, run.stderr
        got = _scenes(out)
        assert set(got) == {f"scene_{k:06d}.exr" for k in Shard(i, 2).select(range(COUNT))}
        assert all(got[name] == ref[name] for name in got)
        m = json.loads((out / "manifest.json").read_text())
        assert m["shard"] == {"index": i, "count": 2, "complete": True} and m["complete"] is False
        shards.append(out)
    merged = tmp_path / "merged"
    run = _neucomp(["datagen", "merge", *map(str, shards), "--out", str(merged)])
    assert run.returncode == 0, run.stderr
    assert "4 of 4 scenes" in run.stdout and "complete" in run.stdout
    assert _scenes(merged) == ref
    mine, theirs = (json.loads((d / "manifest.json").read_text()) for d in (merged, reference))
    assert mine["scenes"] == theirs["scenes"] and mine["settings"] == theirs["settings"]
    assert mine["complete"] is True and mine["generator_version"] == theirs["generator_version"]
    assert sorted(k for ks in mine["rendered_on"].values() for k in ks) == list(range(COUNT))
    assert _dot_files(merged) == []
    # A shard of another dataset is refused.
    other = tmp_path / "other"
    run = _neucomp([*DATAGEN[:-1], "--seed", "24", "-q", "--out", str(other), "--workers", "1", "--shard", "0/4"])
    assert run.returncode == 0, run.stderr
    run = _neucomp(["datagen", "merge", str(shards[0]), str(other), "--out", str(tmp_path / "m2")])
    assert run.returncode == 2 and "another dataset" in run.stderr


# -------------------------------------------------------- a Ray cluster

@pytest.mark.ray
@pytest.mark.slow
def test_ray_executor_writes_the_bytes_of_the_local_executor(reference, cluster, tmp_path):
    out = tmp_path / "ray"
    run = _driver(_ray_argv(cluster, out), cluster)
    assert run.returncode == 0, _why(run, cluster)
    assert _scenes(out) == _scenes(reference)
    assert re.search(r"4 of 4 scenes .* 0 task\(s\) rerun by Ray", run.stdout), run.stdout
    mine, theirs = (json.loads((d / "manifest.json").read_text()) for d in (out, reference))
    assert mine["scenes"] == theirs["scenes"] and mine["complete"] is True
    assert mine["generator_version"] == theirs["generator_version"]
    assert sorted(k for ks in mine["rendered_on"].values() for k in ks) == list(range(COUNT))
    assert _dot_files(out) == []


@pytest.mark.ray
@pytest.mark.slow
def test_a_killed_ray_worker_s_scene_is_rendered_again(reference, cluster, tmp_path):
    out = tmp_path / "worker_killed"
    proc = _start(_ray_argv(cluster, out), cluster.env(_env()))
    try:
        # A worker busy with a scene (its first: imports and all, seconds long).
        _wait_for(lambda: cluster.workers(TASK_TITLE), proc, "a Ray worker rendering a scene")
        victim = cluster.workers(TASK_TITLE)[0]
        time.sleep(1.0)          # inside the task (a first scene: seconds of imports before it renders)
        os.kill(victim, signal.SIGKILL)
        out_text, err = proc.communicate(timeout=300)
    finally:
        _stop(proc)
    assert proc.returncode == 0, f"{err}\n{cluster.driver_log(proc.pid)}"
    match = re.search(r"(\d+) task\(s\) rerun by Ray", out_text)
    assert match and int(match.group(1)) >= 1, out_text
    assert _scenes(out) == _scenes(reference)       # none missing, doubled or half-written
    assert _dot_files(out) == []


@pytest.mark.ray
@pytest.mark.slow
def test_a_second_driver_is_refused_and_a_killed_driver_resumes(reference, cluster, tmp_path):
    out = tmp_path / "driver_killed"
    argv = _ray_argv(cluster, out)
    env = cluster.env(_env())
    ref = _scenes(reference)
    proc = _start(argv, env)
    try:
        _wait_for(lambda: cluster.workers(TASK_TITLE), proc, "the first driver's tasks running")
        # 1. A second driver on the same folder: refused at once, naming the lock.
        second = _neucomp(argv, env=env)
        assert second.returncode == 2, _why(second, cluster)
        assert "in use by another run" in second.stderr and str(out / ".neucomp.lock") in second.stderr
        # 2. The first driver killed outright in the middle of the run.
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        _stop(proc)
    kept = {name: data for name, data in _scenes(out).items() if not name.startswith(".")}
    assert len(kept) < COUNT, "the run ended before its driver could be killed"
    assert all(kept[name] == ref[name] for name in kept)        # whole scenes only
    # Ray ends the dead driver's tasks: nothing goes on rendering for it.
    _wait_for(lambda: not cluster.workers(TASK_TITLE), None, "the dead driver's tasks to stop", seconds=60)
    # 3. The same command again: it resumes and finishes with the local executor's files.
    run = _driver(argv, cluster)
    assert run.returncode == 0, _why(run, cluster)
    assert _scenes(out) == ref
    assert _dot_files(out) == []
    m = json.loads((out / "manifest.json").read_text())
    assert m["complete"] is True


# ------------------------------------------------------- batch replay

BATCH_GRAPH = {
    "schema": 1,
    "nodes": {
        "photo": {"type": "load_image", "params": {"path": "x.png"}},
        "blend": {"type": "blend", "inputs": {"background": ["photo", "image"]}},
        "viewer": {"type": "viewer", "inputs": {"image": ["blend", "composite"]}},
        "export": {"type": "export_stack", "params": {"path": "x.exr"},
                   "inputs": {"composite": ["blend", "composite"], "background": ["photo", "image"]}},
    },
}


def _batch_inputs(folder: Path, count: int = 3):
    import numpy as np

    from nodes.graph_file import loads_graph
    from renderer.image_io import write_image
    folder.mkdir()
    rng = np.random.default_rng(5)
    photos = []
    for k in range(count):
        write_image(folder / f"p{k}.png", rng.random((12, 16, 3), dtype=np.float32))
        photos.append(folder / f"p{k}.png")
    (folder / "missing.png").unlink(missing_ok=True)
    photos.append(folder / "missing.png")                 # one failure, reported as such on both paths
    return lambda: loads_graph(json.dumps(BATCH_GRAPH), base_dir=str(folder)), photos


def _folder(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


@pytest.mark.ray
@pytest.mark.slow
def test_batch_replay_on_ray_writes_the_files_of_the_local_run(cluster, tmp_path, monkeypatch):
    from nodes.batch import replay
    graph, photos = _batch_inputs(tmp_path / "photos")
    out = tmp_path / "out"          # both runs write here (a stack's header records its own path)
    local = replay(graph(), photos, out, layers=True)
    assert len(local.written) == 3 and len(local.failures) == 1
    theirs = _folder(out)
    out.rename(tmp_path / "local")
    for key, value in cluster.env().items():
        monkeypatch.setenv(key, value)
    on_ray = replay(graph(), photos, out, layers=True, executor=ExecutorSpec("ray", cluster.address))
    assert on_ray.written == local.written and on_ray.failures == local.failures
    mine = _folder(out)
    assert mine == theirs
    # The command line: neucomp run ... --executor ray --address (exit 1: one photo is missing).
    shutil.rmtree(out)
    graph_file = tmp_path / "photos" / "graph.json"
    graph_file.write_text(json.dumps(BATCH_GRAPH))
    run = _driver(["run", str(graph_file), "--input", *map(str, photos), "--output", str(out), "--layers", "-q",
                   "--executor", "ray", "--address", cluster.address], cluster)
    assert run.returncode == 1 and f"FAILED {photos[3]}" in run.stderr, _why(run, cluster)
    mine = _folder(out)
    assert sorted(mine) == ["p0.exr", "p0.png", "p1.exr", "p1.png", "p2.exr", "p2.png"]
    assert mine == theirs
    # A shard takes every other photo.
    half = replay(graph(), photos, tmp_path / "shard1", layers=True, executor=ExecutorSpec(shard=Shard(1, 2)))
    assert list(half.written) == [str(photos[1])] and [p for p, _ in half.failures] == [str(photos[3])]


# ------------------------------------------------------------- evaluation

@pytest.mark.ray
@pytest.mark.slow
def test_evaluation_shards_on_ray_give_the_local_figures(cluster, tmp_path, monkeypatch):
    import torch
    from test_nets_support import make_tiny_dataset

    from nets.evaluate import evaluate, shard_spans
    from nets.layout import NET_NAMES, NET_SPECS
    from nets.export import export_net, layout_metadata
    from nets.models import build_nets
    data, models = tmp_path / "data", tmp_path / "models"
    make_tiny_dataset(data, count=8, split=(2, 1, 5))
    models.mkdir()
    torch.manual_seed(0)
    nets = build_nets().eval()
    for kind in NET_NAMES:
        export_net(nets[kind], kind, models / NET_SPECS[kind].file_name,
                   {"neucomp_model": kind, "input_layout": layout_metadata(kind)})
    assert shard_spans(5, 2, 2) == [(0, 2), (2, 4), (4, 5)]
    local = evaluate(data, models, batch_size=2, panoramas=[], progress=False)
    for key, value in cluster.env().items():
        monkeypatch.setenv(key, value)
    on_ray = evaluate(data, models, batch_size=2, panoramas=[], progress=False, shard_scenes=2,
                      executor=ExecutorSpec("ray", cluster.address))
    assert local["scenes"] == on_ray["scenes"] == 5
    assert json.dumps(on_ray, sort_keys=True, default=float) == json.dumps(local, sort_keys=True, default=float)
    with pytest.raises(InputError, match="--shard"):
        evaluate(data, models, batch_size=2, panoramas=[], progress=False, executor=ExecutorSpec(shard=Shard(0, 2)))
