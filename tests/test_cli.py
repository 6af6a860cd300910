"""The neucomp command line end to end: batch replay with progress, layer
stacks that a second reader (Debian's exrheader) lists, failure summaries
and clear errors with non-zero exits."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from renderer.image_io import read_image, write_image
from resources import RESOURCES_DIR

GRAPH = str(RESOURCES_DIR / "graphs" / "default.json")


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


def test_run_writes_composites_and_stacks(photos, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", GRAPH, "--input", str(photos / "p*.png"), "--output", str(out), "--layers"])
    assert code == 0
    err = capsys.readouterr().err
    assert "3/3" in err and "photos" in err            # tqdm progress bar
    for k in range(3):
        composite = read_image(out / f"p{k}.png").rgb
        original = read_image(photos / f"p{k}.png").rgb
        assert np.allclose(composite, original, atol=1e-6)   # default graph without object: I = B
        assert (out / f"p{k}.exr").exists()
    if shutil.which("exrheader"):
        header = subprocess.run(["exrheader", str(out / "p0.exr")], capture_output=True, text=True, check=True).stdout
        for channel in ("R", "G", "B", "B.R", "B.G", "B.B", "composite.R"):
            assert f"\n    {channel}," in header or f" {channel}, " in header, channel
        assert "neucomp_sh_coefficients" in header


def test_a_failing_photo_is_reported_and_the_others_finish(photos, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", GRAPH, "--input", str(photos / "*.png"), str(tmp_path / "missing.png"),
                 "--output", str(out), "-q"])
    assert code == 1
    err = capsys.readouterr().err
    assert "3 photo(s) written" in err and "2 failed" in err
    assert "broken.png" in err and "missing.png" in err
    assert sorted(p.name for p in out.iterdir()) == ["p0.png", "p1.png", "p2.png"]


def test_set_applies_and_unknown_targets_are_refused(photos, tmp_path, capsys):
    out = tmp_path / "o"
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


def test_unbuilt_parts_say_so_and_fail():
    assert main(["datagen", "--count", "3"]) == 3
    assert main(["bench", "nets"]) == 3


def test_demo_writes_what_exists(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--output", str(out)]) == 0
    assert (out / "photo.png").exists() and (out / "photo.exr").exists()
