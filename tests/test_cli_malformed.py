"""Malformed invocations of every command (issue 20 item 1): each ends with a
documented non-zero exit status and one short line on stderr, never a
traceback.  Run in-process through :func:`app.cli.main` (fast); a handful go
through a real process to check the exit status end to end, SIGINT and SIGTERM
included."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from app import cli
from renderer.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
RAW = ROOT / "resources" / "graphs" / "raw.json"
PHOTO = ROOT / "resources" / "demo" / "photo.png"
USAGE, INPUT, NOT_BUILT, INTERNAL = 2, 2, 3, 70


def _graph(mutate) -> str:
    doc = json.loads(RAW.read_text())
    mutate(doc)
    return json.dumps(doc)


#: graph files written into tmp_path: name -> text (or bytes)
GRAPHS = {
    "empty.json": "",
    "blank.json": "  \n\t ",
    "invalid.json": '{"schema": 1, "nodes": {',
    "latin1.json": b"\xff\xfe{ }",
    "deep.json": '{"schema": 1, "nodes": {}, "ui": ' + "[" * 100_000 + "]" * 100_000 + "}",
    "digits.json": '{"schema": 1, "nodes": {}, "x": ' + "7" * 5000 + "}",
    "list.json": "[1, 2, 3]",
    "nan_param.json": _graph(lambda d: d["nodes"]["light"]["params"].__setitem__("yaw_deg", float("nan"))),
    "inf_param.json": _graph(lambda d: d["nodes"]["render"]["params"].__setitem__("net_short_side", float("inf"))),
    "huge_int.json": _graph(lambda d: d["nodes"]["render"]["params"].__setitem__("net_short_side", 10 ** 400)),
    "newer.json": _graph(lambda d: d.__setitem__("schema", 99)),
    "node_newer.json": _graph(lambda d: d["nodes"]["light"].__setitem__("version", 99)),
    "unknown_type.json": _graph(lambda d: d["nodes"]["light"].__setitem__("type", "warp_drive")),
    "bad_link.json": _graph(lambda d: d["nodes"]["blend"]["inputs"].__setitem__("background", ["nope", "image"])),
    "link_shape.json": _graph(lambda d: d["nodes"]["blend"]["inputs"].__setitem__("background", "photo")),
    "cycle.json": _graph(lambda d: d["nodes"]["render"]["inputs"].__setitem__("background", ["blend", "composite"])),
    "ui_nan.json": _graph(lambda d: d.__setitem__("ui", {"positions": {"photo": [float("nan"), 0]}})),
    "override_inf.json": _graph(lambda d: d["nodes"]["blend"].__setitem__(
        "overrides", {"composite": {"kind": "constant", "value": [float("inf")]}})),
    "override_long.json": _graph(lambda d: d["nodes"]["blend"].__setitem__(
        "overrides", {"composite": {"kind": "constant", "value": [0.5] * 10_000}})),
    "bad_param.json": _graph(lambda d: d["nodes"]["light"]["params"].__setitem__("nonsense", 1)),
    "bad_choice.json": _graph(lambda d: d["nodes"]["light"]["params"].__setitem__("mode", 7)),
}

RUN = ["run", "{graph}", "-i", "{photo}", "-o", "{tmp}/out"]
TR = ["train", "--data", "{tmp}/missing", "--stage", "light", "--out", "{tmp}/run"]
DG = ["datagen", "--out", "{tmp}/ds", "--quiet"]

#: (argv, expected exit status); placeholders: {tmp} the test folder, {file} a
#: regular file there, {graph} the bundled raw graph, {photo} the demo photo,
#: {g:NAME} a graph file of GRAPHS.
CASES: list[tuple[list[str], int]] = [
    # the top level
    ([], USAGE), (["bogus"], USAGE), (["--nope"], USAGE), (["--debug"], USAGE), (["--debug", "bogus"], USAGE),
    # run: usage
    (["run"], USAGE), (["run", "{graph}"], USAGE), (["run", "{graph}", "-i", "{photo}"], USAGE),
    (RUN + ["--format", "bmp"], USAGE), (RUN + ["--frobnicate"], USAGE), (RUN + ["--set"], USAGE),
    (["run", "{graph}", "-i", "-o", "{tmp}/out"], USAGE),
    # run: graph files
    (["run", "{tmp}/missing.json", "-i", "{photo}", "-o", "{tmp}/out"], INPUT),
    (["run", "{tmp}", "-i", "{photo}", "-o", "{tmp}/out"], INPUT),
    (["run", "{file}/g.json", "-i", "{photo}", "-o", "{tmp}/out"], INPUT),
    *[(["run", "{g:" + name + "}", "-i", "{photo}", "-o", "{tmp}/out"], INPUT) for name in GRAPHS],
    # run: --set and --input-node
    (RUN + ["--set", "novalue"], INPUT), (RUN + ["--set", "nope.x=1"], INPUT), (RUN + ["--set", "light.nope=1"], INPUT),
    (RUN + ["--set", "light.yaw_deg=NaN"], INPUT), (RUN + ["--set", "light.yaw_deg=1e999"], INPUT),
    (RUN + ["--set", "light.yaw_deg=-Infinity"], INPUT), (RUN + ["--set", "light.yaw_deg=9999"], INPUT),
    (RUN + ["--set", "render.net_short_side=1.5"], INPUT), (RUN + ["--set", "light.coefficients=[1,2]"], INPUT),
    (RUN + ["--set", "light.mode=sideways"], INPUT), (RUN + ["--set", "=3"], INPUT),
    (RUN + ["--input-node", "nope"], INPUT),
    # run: output folders and photos
    (["run", "{graph}", "-i", "{photo}", "-o", "{file}"], INPUT),
    (["run", "{graph}", "-i", "{photo}", "-o", "{file}/sub"], INPUT),
    (["run", "{graph}", "-i", "{photo}", "-o", "{file}/sub/deeper"], INPUT),
    (["run", "{graph}", "-i", "{tmp}/nope.png", "-o", "{tmp}/out"], 1),
    (["run", "{graph}", "-i", "{tmp}/*.nothing", "-o", "{tmp}/out"], 1),
    # demo, nodes, bench
    (["demo", "-o", "{file}"], INPUT), (["demo", "-o", "{file}/sub"], INPUT), (["demo", "--bogus"], USAGE),
    (["demo", "extra"], USAGE), (["nodes", "--bogus"], USAGE), (["nodes", "extra"], USAGE),
    (["bench"], USAGE), (["bench", "bogus"], USAGE), (["bench", "render", "--bogus"], USAGE),
    # datagen
    (["datagen"], INPUT), (["datagen", "--count", "1", "--quiet"], INPUT), (DG + ["--count", "0"], USAGE),
    (DG + ["--count", "-5"], USAGE), (DG + ["--count", "abc"], USAGE), (DG + ["--count", "1000000000"], USAGE),
    (DG + ["--count", "1.5"], USAGE), (DG + ["--count", "1", "--res", "0"], USAGE),
    (DG + ["--count", "1", "--res", "100000"], USAGE), (DG + ["--count", "1", "--spp", "0"], USAGE),
    (DG + ["--count", "1", "--spp", "1000000000"], USAGE), (DG + ["--count", "1", "--seed", "-1"], USAGE),
    (DG + ["--count", "1", "--seed", "1" + "0" * 30], USAGE), (DG + ["--count", "1", "--workers", "0"], USAGE),
    (DG + ["--count", "1", "--workers", "100000"], USAGE), (DG + ["--count", "1", "--bounces", "0"], USAGE),
    (DG + ["--count", "1", "--split", "nan", "0", "1"], USAGE), (DG + ["--count", "1", "--split", "0.5", "0.5"], USAGE),
    (DG + ["--count", "1", "--split", "-1", "1", "1"], USAGE), (DG + ["--count", "1", "--split", "inf", "0", "0"], USAGE),
    (DG + ["--count", "1", "--split", "0.5", "0.5", "0.5"], INPUT),
    (["datagen", "--count", "1", "--out", "{file}/sub", "--quiet"], INPUT),
    (["datagen", "preview"], INPUT), (["datagen", "preview", "{tmp}/missing"], INPUT),
    (["datagen", "preview", "{file}"], INPUT), (["datagen", "preview", "{tmp}", "--preview-count", "0"], USAGE),
    (["datagen", "frobnicate"], USAGE),
    # train
    (["train"], USAGE), (["train", "--data", "d", "--stage", "bogus", "--out", "r"], USAGE),
    (TR + ["--lr", "-1"], USAGE), (TR + ["--lr", "nan"], USAGE), (TR + ["--lr", "inf"], USAGE), (TR + ["--lr", "0"], USAGE),
    (TR + ["--lr", "abc"], USAGE), (TR + ["--lr", "1e9"], USAGE), (TR + ["--epochs", "0"], USAGE),
    (TR + ["--batch-size", "-1"], USAGE), (TR + ["--max-steps", "1000000000"], USAGE), (TR + ["--seed", "-1"], USAGE),
    (TR + ["--device", "tpu"], USAGE), (TR + ["--freeze", "bogus"], USAGE), (TR + ["--real-crops", "-1"], USAGE),
    (TR + ["--threads", "0"], USAGE), (TR + ["--val-every", "x"], USAGE),
    # eval, export
    (["eval"], USAGE), (["eval", "--data", "d", "--split", "bogus"], USAGE), (["eval", "--data", "d", "--batch-size", "0"], USAGE),
    (["eval", "--data", "d", "--limit", "-2"], USAGE), (["export"], USAGE), (["export", "r", "--nets", "bogus"], USAGE),
    # lighting
    (["lighting"], USAGE), (["lighting", "bogus"], USAGE), (["lighting", "fetch", "--bogus"], USAGE),
    (["lighting", "list", "--cache", "{tmp}/missing"], INPUT), (["lighting", "list", "--cache", "{file}"], INPUT),
    (["lighting", "sheet"], USAGE), (["lighting", "sheet", "x.jpg", "--cache", "{tmp}/missing"], INPUT),
    (["lighting", "sheet", "{file}/sub/x.png", "--cache", "{tmp}/missing"], INPUT),
    (["lighting", "fit", "--cache", "{tmp}/missing"], INPUT), (["lighting", "fit", "--synthetic-weight", "abc"], USAGE),
    (["lighting", "eval", "--views", "0"], INPUT), (["lighting", "eval", "--views", "-1"], INPUT),
    (["lighting", "eval", "--views", "abc"], USAGE), (["lighting", "eval", "--seed", "x"], USAGE),
    (["lighting", "eval", "--cache", "{tmp}/missing"], INPUT),
]


@pytest.fixture
def place(tmp_path, monkeypatch):
    """The test folder with a regular file and the graph files; logs go into it."""
    (tmp_path / "file.txt").write_text("a file, not a folder\n")
    for name, text in GRAPHS.items():
        (tmp_path / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)

    def expand(argv):
        out = []
        for a in argv:
            if a.startswith("{g:"):
                a = str(tmp_path / a[3:-1])
            out.append(a.format(tmp=tmp_path, file=tmp_path / "file.txt", graph=RAW, photo=PHOTO))
        return out
    return expand


def test_there_are_enough_cases():
    assert len(CASES) >= 80
    commands = {argv[0] for argv, _ in CASES if argv and not argv[0].startswith("-")}
    assert {"run", "demo", "nodes", "bench", "datagen", "train", "eval", "export", "lighting"} <= commands


# Cases that run for more than a few seconds before they fail (make test-fast leaves them out).
SLOW_CASES = [["datagen", "--count", "1", "--out", "{file}/sub", "--quiet"]]


@pytest.mark.parametrize("argv, status", [pytest.param(a, s, marks=pytest.mark.slow) if a in SLOW_CASES else (a, s)
                                          for a, s in CASES],
                         ids=[" ".join(a)[:60] or "(nothing)" for a, _ in CASES])
def test_malformed_invocation(argv, status, place, capsys):
    code = cli.main(place(argv))
    out, err = capsys.readouterr()
    assert code == status, err
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.strip() and "photos:" not in line]
    if status != 1:          # a batch reports each failed item and a summary
        assert len(lines) == 1, err
        assert len(lines[0]) <= 2 * cli.MAX_MESSAGE, lines[0]
        assert lines[0].startswith("neucomp"), lines[0]
    assert "internal error" not in err


def test_huge_integer_in_set_is_not_an_internal_error(place, capsys):
    """``--set`` parses its value with ``json.loads`` in :mod:`nodes.batch`."""
    code = cli.main(place(RUN + ["--set", "render.net_short_side=" + "1" * 5000]))
    err = capsys.readouterr().err
    assert "Traceback" not in err and code == INPUT
    assert "too large" in err


# ----- errors that are not the project's own --------------------------------------------------------------
@pytest.mark.parametrize("exc, status, words", [
    (RuntimeError("boom\nsecond line"), INTERNAL, "internal error: RuntimeError: boom second line (details in"),
    (ZeroDivisionError("x"), INTERNAL, "internal error: ZeroDivisionError"),
    (MemoryError(), INPUT, "not enough memory"),
    (NotADirectoryError(20, "Not a directory", "/x/file.txt/sub"), INPUT, "/x/file.txt/sub: Not a directory"),
    (PermissionError(13, "Permission denied", "/ro/out"), INPUT, "/ro/out: Permission denied"),
    (OSError(28, "No space left on device"), INPUT, "No space left on device"),
    (KeyboardInterrupt(), 130, "interrupted"),
    (cli.Terminated(), 143, "terminated"),
    (InputError("bad\nthing"), INPUT, "error: bad thing"),
])
def test_every_error_is_one_line(exc, status, words, place, capsys, monkeypatch, tmp_path):
    def fail(args, extra):
        raise exc
    monkeypatch.setattr(cli, "_dispatch", fail)
    assert cli.main(["nodes"]) == status
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err
    if status == INTERNAL:
        logs = list((tmp_path / "cache" / "logs").glob("neucomp-nodes-*.log"))
        assert len(logs) == 1 and str(logs[0]) in err
        text = logs[0].read_text()
        assert "Traceback" in text and type(exc).__name__ in text and not list(logs[0].parent.glob(".*"))


def test_debug_re_raises_and_an_unwritable_log_is_named(place, capsys, monkeypatch, tmp_path):
    def fail(args, extra):
        raise RuntimeError("boom")
    monkeypatch.setattr(cli, "_dispatch", fail)
    with pytest.raises(RuntimeError):
        cli.main(["--debug", "nodes"])
    monkeypatch.setenv("NEUCOMP_CACHE_DIR", str(tmp_path / "file.txt" / "cache"))
    assert cli.main(["nodes"]) == INTERNAL
    err = capsys.readouterr().err
    assert "no log written" in err and "--debug" in err and err.count("\n") == 1


def test_help_and_the_docs_list_the_exit_codes(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "70 internal error" in out and "143" in out
    for code in ("70", "130", "143"):
        assert code in cli.__doc__
    readme = (ROOT / "README.md").read_text()
    assert "70 internal error" in readme and "143" in readme


# ----- end to end, in a real process --------------------------------------------------------------------
def _neucomp(args, env=None, **kw):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})}, **kw)


@pytest.mark.parametrize("args, status", [
    (["--nope"], USAGE), (["run", "missing.json", "-i", "x.png", "-o", "out/x"], INPUT),
    (["datagen", "--count", "1000000000"], USAGE), (["train", "--data", "d", "--stage", "light", "--out", "r", "--lr", "nan"], USAGE),
])
def test_exit_status_end_to_end(args, status):
    r = _neucomp(args)
    assert r.returncode == status and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


_WAIT = textwrap.dedent("""
    import signal, sys, time
    # as in a foreground shell: a test run started in the background inherits SIGINT ignored
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from app import cli
    def wait(args, extra):
        print("ready", flush=True)
        time.sleep(60)
    cli._dispatch = wait
    sys.exit(cli.main(["nodes"]))
""")


@pytest.mark.parametrize("sig, status, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")])
def test_signals_end_to_end(sig, status, word):
    p = subprocess.Popen([sys.executable, "-c", _WAIT], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(sig)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == status and word in err and "Traceback" not in err


def test_internal_error_end_to_end(tmp_path):
    code = "import sys; from app import cli; cli._dispatch = lambda a, e: 1 / 0; sys.exit(cli.main(['nodes']))"
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "NEUCOMP_CACHE_DIR": str(tmp_path)})
    assert r.returncode == INTERNAL and "Traceback" not in r.stderr
    assert "internal error: ZeroDivisionError: division by zero (details in " + str(tmp_path / "logs") in r.stderr
