"""The neucomp command line end to end: batch replay with progress, layer
stacks that a second reader (Debian's exrheader) lists, failure summaries
and clear errors with non-zero exits."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from renderer.image_io import read_image, write_image
from resources import RESOURCES_DIR

RAW_GRAPH = str(RESOURCES_DIR / "graphs" / "raw.json")

#: photo → blend → viewer, plus a layer export: the composite must equal the photo.
PASS_THROUGH = {
    "schema": 1,
    "nodes": {
        "photo": {"type": "load_image", "params": {"path": "x.png"}},
        "light": {"type": "sh_light"},
        "blend": {"type": "blend", "inputs": {"background": ["photo", "image"]}},
        "viewer": {"type": "viewer", "inputs": {"image": ["blend", "composite"]}},
        "export": {"type": "export_stack", "inputs": {"composite": ["blend", "composite"],
                                                      "background": ["photo", "image"], "sh": ["light", "sh"]}},
    },
}


@pytest.fixture(scope="module")
def graph_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("graph") / "pass.json"
    p.write_text(json.dumps(PASS_THROUGH))
    return str(p)


@pytest.fixture
def photos(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        write_image(folder / f"p{k}.png", rng.random((24, 32, 3), dtype=np.float32))
    (folder / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    return folder


def test_help_lists_subcommands():
    exe = Path(sys.executable).parent / "neucomp"
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, check=True).stdout
    for sub in ("gui", "run", "datagen", "train", "eval", "export", "bench"):
        assert sub in out


def test_run_writes_composites_and_stacks(photos, tmp_path, capsys, graph_file):
    out = tmp_path / "out"
    code = main(["run", graph_file, "--input", str(photos / "p*.png"), "--output", str(out), "--layers"])
    assert code == 0
    err = capsys.readouterr().err
    assert "3/3" in err and "photos" in err            # tqdm progress bar
    for k in range(3):
        composite = read_image(out / f"p{k}.png").rgb
        original = read_image(photos / f"p{k}.png").rgb
        assert np.allclose(composite, original, atol=1e-6)   # no object: I = B
        assert (out / f"p{k}.exr").exists()
    if shutil.which("exrheader"):
        header = subprocess.run(["exrheader", str(out / "p0.exr")], capture_output=True, text=True, check=True).stdout
        # a new Export Layer Stack node names the layers descriptively (node version 3)
        for channel in ("R", "G", "B", "background.R", "background.G", "background.B", "composite.R"):
            assert f"\n    {channel}," in header or f" {channel}, " in header, channel
        assert "neucomp_sh_coefficients" in header and 'neucomp_layer_names (type string): "descriptive"' in header


def test_a_failing_photo_is_reported_and_the_others_finish(photos, tmp_path, capsys, graph_file):
    out = tmp_path / "out"
    code = main(["run", graph_file, "--input", str(photos / "*.png"), str(tmp_path / "missing.png"),
                 "--output", str(out), "-q"])
    assert code == 1
    err = capsys.readouterr().err
    assert "3 photo(s) written" in err and "2 failed" in err
    assert "broken.png" in err and "missing.png" in err
    assert sorted(p.name for p in out.iterdir()) == ["p0.png", "p1.png", "p2.png"]


def test_set_applies_and_unknown_targets_are_refused(photos, tmp_path, capsys, graph_file):
    out = tmp_path / "o"
    GRAPH = graph_file
    assert main(["run", GRAPH, "-i", str(photos / "p0.png"), "-o", str(out), "-q",
                 "--set", "blend.shadow_gain=0.5"]) == 0
    assert main(["run", GRAPH, "-i", str(photos / "p0.png"), "-o", str(out), "--set", "nosuch.x=1"]) == 2
    assert "no node 'nosuch'" in capsys.readouterr().err
    assert main(["run", GRAPH, "-i", str(photos / "p0.png"), "-o", str(out), "--set", "blend.gain=1"]) == 2
    assert "no parameter 'gain'" in capsys.readouterr().err
    assert main(["run", GRAPH, "-i", str(photos / "p0.png"), "-o", str(out), "--set", "blend.shadow_gain=9"]) == 2
    assert "above the maximum" in capsys.readouterr().err


def test_bad_graph_file_is_one_message(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": 1, "nodes": {"x": {"type": "warp_drive"}}}')
    assert main(["run", str(bad), "-i", "a.png", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "warp_drive" in err and "Traceback" not in err


def test_every_command_is_a_module_in_the_table():
    """One module per command, in the plain table; no scaffold for parts that are not built."""
    import importlib
    from app import cli
    assert not hasattr(cli, "NOT_BUILT") and not hasattr(cli, "_not_built")
    for name, (module, add, run) in cli.COMMANDS.items():
        m = importlib.import_module(module)
        assert callable(getattr(m, add)) and callable(getattr(m, run)), name
        assert module != "app.cli"
    subparsers = next(a for a in cli._parser()._actions if a.dest == "command")
    assert list(subparsers.choices) == list(cli.COMMANDS)
    assert "not built" not in cli._parser().format_help()


@pytest.mark.gl
def test_demo_writes_what_exists(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)          # a relative --output is relative to the working folder
    assert main(["demo", "--output", "demo"]) == 0
    assert (tmp_path / "demo" / "photo.png").exists() and (tmp_path / "demo" / "photo.exr").exists()


@pytest.mark.gl
def test_raw_graph_replays_with_documented_sets(tmp_path):
    """The README's example: move the object and change the lighting from the
    command line; the composite differs from the photo only around the object,
    and moving the object moves that difference."""
    photo = RESOURCES_DIR / "demo" / "photo.png"
    b = read_image(photo).rgb
    centres = []
    for x in (-600.0, 600.0):
        out = tmp_path / f"x{x:+.0f}"
        assert main(["run", RAW_GRAPH, "-i", str(photo), "-o", str(out), "-q", "--set", f"object.x={x}",
                     "--set", "light.coefficients=[3.4,-0.5,2.5,1.5,-0.3,-0.5,0.8,1.3,0.35]"]) == 0
        diff = np.abs(read_image(out / "photo.png").rgb - b).max(axis=2) > 0.02
        assert 200 < diff.sum() < 0.1 * diff.size
        centres.append(np.nonzero(diff)[1].mean())
    assert centres[1] - centres[0] > 100      # the object moved right in the image
