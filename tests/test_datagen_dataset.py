"""Dataset writing: files, manifest, determinism, resume, refusal, bad input, full disk, preview, CLI."""
from __future__ import annotations

import argparse
import errno
import json
import shutil

import numpy as np
import OpenEXR
import pytest

from datagen import cli, dataset
from datagen.dataset import (
    DatasetSettings,
    generate,
    plan_dataset,
    scene_file,
    scene_split,
)
from datagen.preview import contact_sheet
from renderer.errors import InputError
from renderer.layer_stack import read_layer_stack
from renderer.sh import SH_COUNT

# Procedural lighting only (no map projection), tiny renders.
SETTINGS = DatasetSettings(count=3, res=16, spp=2, seed=11, max_bounces=2, builtin=False)
PER_BASIS = ("C", "Rspec", "Rglossy", "SspecB", "SglossyB", "Sdiffn", "Sdiffd")


def make(out, settings=SETTINGS, **kw):
    return generate(plan_dataset(settings, out), quiet=True, **kw)


def files(out):
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


# 2-3 s to render: the tests that use it are marked slow (make test-fast leaves them out).
@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ds"
    result = make(out)
    assert result.done == 3 and result.rendered == 3 and not result.disk_full
    return out


@pytest.mark.slow
def test_scene_files_hold_every_layer_and_the_header(reference):
    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["generator_version"] == dataset.GENERATOR_VERSION
    assert manifest["settings"]["seed"] == 11 and len(manifest["scenes"]) == 3
    for entry in manifest["scenes"]:
        assert entry["split"] == scene_split(11, entry["index"])
    path = reference / scene_file(1)
    stack = read_layer_stack(path)
    names = set(stack.layers)
    expected = {"B", "A", "I", "R", "S", "M"} | {f"{n}_sh{i}" for n in PER_BASIS for i in range(SH_COUNT)}
    assert names == expected
    assert stack.channel_names("C_sh4") == ["R", "G", "B"] and stack.channel_names("Sdiffn_sh0") == ["Y"]
    assert stack.channel_names("A") == ["A"]
    channels = OpenEXR.File(str(path), separate_channels=True).channels()
    assert channels["C_sh3.R"].pixels.dtype == np.float16 and channels["B.R"].pixels.dtype == np.float32
    meta = stack.metadata
    assert meta["scene_index"] == 1 and meta["scene_seed"] == dataset.scene_seed(11, 1)
    assert len(meta["sh"]) == 9 and "factors" in meta["window"] and meta["camera"]["fov_y_deg"] > 45
    assert meta["objects"][meta["foreground"]]["role"] == "foreground"
    assert meta["generator_version"] == dataset.GENERATOR_VERSION
    # the header's lighting is the one the layers were rendered with: Σ c_i Sdiffd^i ≈ Σ c_i d_i on the floor
    c = np.array(meta["sh"])
    sd = np.stack([stack.layer(f"Sdiffd_sh{i}")[..., 0] for i in range(9)])
    floor_mean = np.tensordot(c, sd, axes=(0, 0)).mean()
    d = np.array([0.282095, 0, 0.325735, 0, 0, 0, 0.157696, 0, 0])
    assert abs(floor_mean - c @ d) < 0.15 * abs(c @ d)


@pytest.mark.slow
def test_same_seed_same_bytes(reference, tmp_path):
    out = tmp_path / "again"
    make(out)
    assert files(out) == {k: v for k, v in files(reference).items() if k != "preview.png"}


@pytest.mark.slow
def test_kill_and_resume_equals_an_uninterrupted_run(reference, tmp_path):
    out = tmp_path / "resumed"
    first = make(out, indices=[2])          # "killed" after scene 2 only
    assert first.done == 1
    (out / "scenes" / ".scene_000000.exr.x1y2.exr").write_bytes(b"half a file")  # left by a kill
    second = make(out)                      # the same command again
    assert second.rendered == 2 and second.done == 3
    assert files(out) == {k: v for k, v in files(reference).items() if k != "preview.png"}


@pytest.mark.slow
def test_worker_count_does_not_change_the_files(reference, tmp_path):
    out = tmp_path / "two_workers"
    result = generate(plan_dataset(SETTINGS, out, workers=2), workers=2, quiet=True)
    assert result.done == 3
    assert files(out) == {k: v for k, v in files(reference).items() if k != "preview.png"}


@pytest.mark.slow
def test_other_settings_are_refused_unless_resume(reference, tmp_path):
    out = tmp_path / "other"
    shutil.copytree(reference, out)
    other = DatasetSettings(count=3, res=16, spp=4, seed=12, max_bounces=2, builtin=False)
    with pytest.raises(InputError, match=r"another dataset.*spp, seed"):
        plan_dataset(other, out)
    plan = plan_dataset(other, out, resume=True)
    assert plan.settings == DatasetSettings.from_dict(SETTINGS.as_dict())
    (out / "manifest.json").write_text("{not json")
    with pytest.raises(InputError, match="manifest"):
        plan_dataset(SETTINGS, out)


def _parser():
    p = argparse.ArgumentParser(prog="neucomp")
    cli.add_arguments(p.add_subparsers(dest="command"))
    return p


@pytest.mark.parametrize("argv, message", [
    (["--count", "0"], "--count: must be a positive integer, got '0'"),
    (["--count", "2", "--res", "0"], "--res: must be a positive integer"),
    (["--count", "2", "--spp", "-3"], "--spp: must be a positive integer"),
    (["--count", "2", "--spp", "many"], "--spp: must be a positive integer, got 'many'"),
])
def test_bad_numbers_are_refused(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(["datagen", *argv, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_inputs_give_exit_2_and_a_message(tmp_path, capsys):
    empty = tmp_path / "maps"
    empty.mkdir()
    base = ["datagen", "--count", "1", "--res", "8", "--spp", "1", "--out", str(tmp_path / "o"), "-q",
            "--no-builtin-maps", "--workers", "1"]
    assert cli.run(_parser().parse_args(base + ["--hdri", str(empty)])) == 2
    assert "no readable environment maps" in capsys.readouterr().err
    (empty / "corrupt.hdr").write_bytes(b"#?RADIANCE\nnonsense")
    assert cli.run(_parser().parse_args(base + ["--hdri", str(empty)])) == 2
    assert "corrupt.hdr" in capsys.readouterr().err
    assert cli.run(_parser().parse_args(base + ["--holdout", "blender/nonexistent"])) == 2
    assert "--holdout" in capsys.readouterr().err
    (tmp_path / "afile").write_text("x")
    args = _parser().parse_args(["datagen", "--count", "1", "--out", str(tmp_path / "afile"), "-q"])
    assert cli.run(args) == 2
    assert "not a folder" in capsys.readouterr().err
    assert not (tmp_path / "o" / "scenes").exists() or not any((tmp_path / "o" / "scenes").iterdir())


def test_full_disk_stops_cleanly_and_keeps_finished_scenes(tmp_path, monkeypatch, capsys):
    real = dataset.write_layer_stack
    calls = []

    def filling_disk(path, *a, **k):
        calls.append(path)
        if len(calls) == 2:
            try:
                raise OSError(errno.ENOSPC, "No space left on device")
            except OSError as exc:
                raise InputError(f"could not write {path}: {exc}") from None
        return real(path, *a, **k)

    monkeypatch.setattr(dataset, "write_layer_stack", filling_disk)
    out = tmp_path / "full"
    argv = ["datagen", "--count", "3", "--res", "8", "--spp", "1", "--seed", "3", "--out", str(out), "-q",
            "--no-builtin-maps", "--workers", "1"]
    assert cli.run(_parser().parse_args(argv)) == 1
    err = capsys.readouterr().err
    assert "disk is full" in err and "1 of 3 scenes" in err
    assert sorted(p.name for p in (out / "scenes").iterdir()) == ["scene_000000.exr"]
    assert json.loads((out / "manifest.json").read_text())["complete"] is False
    monkeypatch.setattr(dataset, "write_layer_stack", real)
    assert cli.run(_parser().parse_args(argv)) == 0      # space freed: the same command finishes it
    assert len(list((out / "scenes").iterdir())) == 3


def test_interrupt_keeps_finished_scenes(tmp_path, monkeypatch, capsys):
    real = dataset.write_scene

    def interrupted(plan, index):
        if index == 1:
            raise KeyboardInterrupt
        return real(plan, index)

    monkeypatch.setattr(dataset, "write_scene", interrupted)
    out = tmp_path / "ctrl_c"
    argv = ["datagen", "--count", "2", "--res", "8", "--spp", "1", "--out", str(out), "--no-builtin-maps",
            "--workers", "1", "-q"]
    assert cli.run(_parser().parse_args(argv)) == 130
    assert "resume" in capsys.readouterr().err
    assert [p.name for p in (out / "scenes").iterdir()] == ["scene_000000.exr"]


@pytest.mark.slow
def test_preview_contact_sheet(reference, capsys):
    assert cli.run(_parser().parse_args(["datagen", "preview", str(reference)])) == 0
    from renderer.image_io import read_image
    img = read_image(reference / "preview.png")
    g = 2
    assert img.rgb.shape == (2 * 16 + 3 * g, 3 * 16 + 4 * g, 3)
    # the bottom row is the ALL pass: it differs from the top row (BG) where the foreground is
    top = img.rgb[g:g + 16, g:g + 16]
    bottom = img.rgb[2 * g + 16:2 * g + 32, g:g + 16]
    assert np.abs(top - bottom).max() > 0.05
    with pytest.raises(InputError, match="not a dataset"):
        contact_sheet(reference / "scenes")


def test_benchmark_reports_consistent_figures():
    import io

    from benchmarks.datagen_speed import bench_datagen, print_bench
    r = bench_datagen(res=16, measure_spp=2, scenes=1, workers=2, builtin_maps=False)
    for key in ("overhead_ratio", "scenes_per_min_128spp", "scenes_per_min_512spp", "tracer_rays_per_s",
                "embree_rays_per_s", "raw_cast_rays_per_s"):
        assert r[key] > 0, key
    assert r["overhead_ratio"] >= 1.0      # the tracer cannot be faster than its own ray queries
    assert r["scenes_per_min_512spp"] < r["scenes_per_min_128spp"]
    # the extrapolation is linear in spp: fixed + slope * spp
    assert abs(r["seconds_per_scene_512spp"] - r["seconds_per_scene_128spp"]
               - 384 * r["render_seconds_per_spp"]) < 1e-9
    buf = io.StringIO()
    print_bench(r, file=buf)
    assert "overhead" in buf.getvalue()
