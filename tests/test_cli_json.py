"""The CLI's conventions (issue 19 item 6): every ``--json`` prints exactly one JSON
document on stdout (``neucomp CMD --json | python -m json.tool`` works) with
everything else on stderr; ``-v`` / ``-q`` choose what the loggers print; output
paths default outside the installed package, and the shipped models are never
overwritten without ``--overwrite-shipped``.

Each command runs for real, in a fresh process whose working folder is a
temporary one (so a default ``out/...`` lands there), on small inputs: the fast
ones in the default run, the slow ones (benchmarks, network evaluation) marked
``slow``."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from renderer.image_io import write_image
from resources import RESOURCES_DIR, SHIPPED_MODELS_DIR, is_shipped

ROOT = Path(__file__).resolve().parents[1]


def neucomp(args, cwd, timeout=300, env=None):
    e = dict(os.environ, PYTHONPATH=str(ROOT), NEUCOMP_NODE_PATH="", NEUCOMP_CACHE_DIR=str(Path(cwd) / "cache"))
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=cwd, env=e, capture_output=True, text=True,
                          timeout=timeout)


def one_document(r) -> object:
    """stdout of a --json run, parsed as exactly one JSON document (json.tool's test)."""
    assert r.returncode == 0, r.stderr[-3000:]
    tool = subprocess.run([sys.executable, "-m", "json.tool"], input=r.stdout, capture_output=True, text=True)
    assert tool.returncode == 0, f"stdout is not one JSON document: {tool.stderr}\n{r.stdout[:2000]}"
    return json.loads(r.stdout)


def json_commands() -> set[str]:
    """Every (sub)command that declares --json, read from the parser itself."""
    import argparse
    from app.cli import _parser
    found = set()

    def walk(parser, path):
        for action in parser._actions:
            if "--json" in getattr(action, "option_strings", ()):
                found.add(" ".join(path))
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, path + [name])
    walk(_parser(), [])
    return found


#: every command with --json and the test that runs it (a new --json fails
#: test_every_json_command_is_tested until it gets one)
TESTED = {"nodes": "test_nodes_json", "camera": "test_camera_json", "lighting list": "test_lighting_json",
          "lighting sheet": "test_lighting_json", "lighting fetch": "test_lighting_fetch_json",
          "lighting fit": "test_lighting_json", "lighting eval": "test_lighting_eval_json",
          "eval": "test_eval_json", "bench": "test_bench_json"}


def test_every_json_command_is_tested():
    assert json_commands() == set(TESTED)
    for name in TESTED.values():
        assert callable(globals()[name])


def test_nodes_json(tmp_path):
    doc = one_document(neucomp(["nodes", "--json"], tmp_path))
    assert {"blend", "load_image"} <= {t["type"] for t in doc}


def test_camera_json(tmp_path):
    photo = tmp_path / "grey.png"
    write_image(photo, np.full((60, 80, 3), 0.3, np.float32))
    doc = one_document(neucomp(["camera", str(photo), "--json"], tmp_path))
    assert doc["photo"] == str(photo) and doc["source"] == "none"


# ------------------------------------------------------------------ lighting, on a fake fetched library

def _fake_library(tmp_path, count=2) -> Path:
    """A fetched library of ``count`` real panoramas, as ``neucomp lighting fetch`` leaves it
    (the packages already in its download cache)."""
    from datagen import light_library as lib
    cache = tmp_path / "library"
    (cache / "downloads").mkdir(parents=True)
    rng = np.random.default_rng(3)
    entries = []
    with zipfile.ZipFile(cache / "downloads" / "fakepkg-1.0-py3-none-any.whl", "w") as z:
        for k in range(count):
            img = (rng.random((32, 64, 3), dtype=np.float32) * 0.5 + 0.1)
            img[4:8, 10 + 20 * k:14 + 20 * k] = 40.0             # a bright sun: high dynamic range
            src = tmp_path / f"sky{k}.hdr"
            write_image(src, img)
            data = src.read_bytes()
            z.writestr(f"fakepkg/sky{k}.hdr", data)
            entries.append({"name": f"fake/sky{k}", "source": "pypi", "package": "fakepkg", "version": "1.0",
                            "path": f"fakepkg/sky{k}.hdr", "sha256": hashlib.sha256(data).hexdigest(),
                            "licence": "CC0-1.0", "indoor": False, "real": True, "commercial_ok": True,
                            "format": "hdr", "note": "test"})
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"schema": 1, "entries": entries}))
    lib.fetch(cache, manifest=manifest, progress=False)
    return cache


def test_lighting_json(tmp_path):
    cache = _fake_library(tmp_path)
    listed = one_document(neucomp(["lighting", "list", "--cache", str(cache), "--json"], tmp_path))
    assert listed["count"] == 2
    sheet = one_document(neucomp(["lighting", "sheet", str(tmp_path / "sheet.png"), "--cache", str(cache),
                                  "--json"], tmp_path))
    assert sheet["count"] == 2 and Path(sheet["sheet"]).is_file()
    r = neucomp(["lighting", "fit", "--cache", str(cache), "--json"], tmp_path)
    fit = one_document(r)
    assert fit["panoramas"] == 2 and (tmp_path / "out" / "light_prior.npz").is_file()   # the default: ./out
    assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_lighting_eval_json(tmp_path):
    cache = _fake_library(tmp_path)
    r = neucomp(["lighting", "eval", "--cache", str(cache), "--views", "1", "--json"], tmp_path)
    doc = one_document(r)
    assert doc["protocol"]["evaluated"] == ["fake/sky0", "fake/sky1"]
    assert (tmp_path / "out" / "eval-light.json").is_file() and "wrote" in r.stderr


def test_lighting_fetch_json(tmp_path):
    """fetch of a manifest whose package is already in the download cache (no
    network): one JSON document; the panoramas converted into the cache."""
    cache = _fake_library(tmp_path, count=1)
    r = neucomp(["lighting", "fetch", "--cache", str(cache), "--manifest", str(tmp_path / "manifest.json"),
                 "--json"], tmp_path)
    doc = one_document(r)
    assert doc["count"] == 1 and doc["entries"][0]["name"] == "fake/sky0"


# ------------------------------------------------------------------ eval, bench (slow)

@pytest.fixture
def tiny(tmp_path):
    sys.path.insert(0, str(ROOT / "tests"))
    from test_nets_support import make_tiny_dataset
    folder = tmp_path / "tiny"
    make_tiny_dataset(folder, count=4, split=(2, 1, 1))
    return folder


@pytest.mark.slow
def test_eval_json(tiny, tmp_path):
    r = neucomp(["eval", "--data", str(tiny), "--json", "--quiet"], tmp_path, timeout=600)
    doc = one_document(r)
    assert doc["scenes"] == 1
    # the default report: ./out/eval-test.{json,md}, not the shipped models' folder
    assert (tmp_path / "out" / "eval-test.json").is_file() and "wrote" in r.stderr
    quiet = neucomp(["-q", "eval", "--data", str(tiny), "--json", "--quiet"], tmp_path, timeout=600)
    one_document(quiet)
    assert "wrote" not in quiet.stderr


@pytest.mark.slow
@pytest.mark.parametrize("what", ["render", "datagen", "nets", "pipeline", "gui", "camera", "photo", "reference"])
def test_bench_json(what, tmp_path):
    # the user's cache: bench camera reads the fetched panorama library
    cache = os.environ.get("NEUCOMP_CACHE_DIR") or str(Path.home() / ".cache" / "neucomp")
    r = neucomp(["bench", what, "--json"], tmp_path, timeout=600,
                env={"QT_QPA_PLATFORM": "offscreen", "NEUCOMP_CACHE_DIR": cache, "NEUCOMP_BENCH_QUICK": "1"})
    doc = one_document(r)
    assert isinstance(doc, dict) and doc["machine"]


# ------------------------------------------------------------------ the fd-1 guard, logging levels

def test_json_stdout_guard_sends_fd1_writes_to_stderr(tmp_path):
    """A C library or a child process writing to file descriptor 1 during a --json
    command lands on stderr; the command's own print stays on stdout."""
    script = (
        "import os, subprocess, sys\n"
        "from app import cli\n"
        "def run(args):\n"
        "    os.write(1, b'from C\\n')\n"
        "    subprocess.run([sys.executable, '-c', 'print(\"from a child\")'])\n"
        "    print('{\"ok\": true}')\n"
        "    return 0\n"
        "real = cli._command\n"
        "cli._command = lambda name: (real(name)[0], run)\n"
        "sys.exit(cli._main(['nodes', '--json']))\n")
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, NEUCOMP_CACHE_DIR=str(tmp_path)))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"ok": True}
    assert "from C" in r.stderr and "from a child" in r.stderr


def test_log_levels_of_v_and_q():
    import logging
    from app.cli import log_level
    assert log_level(0, 0) == logging.INFO
    assert log_level(1, 0) == logging.DEBUG and log_level(3, 0) == logging.DEBUG
    assert log_level(0, 1) == logging.WARNING and log_level(0, 2) == logging.ERROR and log_level(0, 5) == logging.ERROR


def test_v_and_q_reach_the_loggers(tmp_path):
    """A broken plugin's warning shows by default and with -q, not with -qq; -v adds debug."""
    folder = tmp_path / "nodes"
    folder.mkdir()
    (folder / "broken.py").write_text("raise RuntimeError('broken on purpose')\n")
    env = {"NEUCOMP_NODE_PATH": str(folder)}
    for flags, shown in (([], True), (["-q"], True), (["-qq"], False), (["--quiet", "--quiet"], False)):
        r = neucomp([*flags, "nodes", "--json"], tmp_path, env=env)
        one_document(r)
        assert ("neucomp nodes: warning: node plugin skipped" in r.stderr) == shown, (flags, r.stderr)
    # the subcommand's own --quiet / -q is still its own flag (neucomp run --quiet)
    from app.cli import _parser
    args = _parser().parse_args(["-q", "run", "g.json", "-i", "p.png", "-o", "o", "--quiet"])
    assert args.log_quiet == 1 and args.quiet is True
    args = _parser().parse_args(["-v", "-v", "run", "g.json", "-i", "p.png", "-o", "o"])
    assert args.log_verbose == 2 and args.quiet is False


# ------------------------------------------------------------------ output defaults, the shipped models

def test_output_defaults_are_outside_the_package():
    from app.cli import _parser
    p = _parser()
    export = p.parse_args(["export", "run"])
    assert export.out == os.path.join("out", "models") and not is_shipped(Path.cwd() / export.out)
    from nets.cli import DEFAULT_EVAL_OUT
    assert not is_shipped(DEFAULT_EVAL_OUT.format(split="test"))
    assert is_shipped(SHIPPED_MODELS_DIR / "light.onnx") and is_shipped(RESOURCES_DIR)
    assert not is_shipped(RESOURCES_DIR.parent / "out")


@pytest.mark.parametrize("argv, option", [
    (["export", "{tmp}/run", "--out", "{models}"], "--out"),
    (["export", "{tmp}/run", "--out", "{models}/sub"], "--out"),
    (["eval", "--data", "{tmp}/d", "--embed"], "--models"),
    (["eval", "--data", "{tmp}/d", "--out", "{models}/eval-test"], "--out"),
    (["lighting", "fit", "--cache", "{tmp}/none", "--out", "{models}/light_prior.npz"], "--out"),
    (["lighting", "eval", "--cache", "{tmp}/none", "--out", "{models}/eval-light"], "--out"),
])
def test_shipped_models_are_never_overwritten_without_the_flag(argv, option, tmp_path):
    before = {p.name: p.stat().st_mtime_ns for p in SHIPPED_MODELS_DIR.iterdir()}
    argv = [a.format(tmp=tmp_path, models=SHIPPED_MODELS_DIR) for a in argv]
    r = neucomp(argv, tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert f"{option} " in r.stderr and "--overwrite-shipped" in r.stderr and len(r.stderr.splitlines()) == 1
    assert {p.name: p.stat().st_mtime_ns for p in SHIPPED_MODELS_DIR.iterdir()} == before
    if argv[0] not in ("eval", "lighting"):
        return
    # with the flag the refusal is gone (the command goes on and fails on the missing dataset or library)
    r = neucomp(argv + ["--overwrite-shipped"], tmp_path)
    assert r.returncode == 2 and "--overwrite-shipped" not in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in SHIPPED_MODELS_DIR.iterdir()} == before
