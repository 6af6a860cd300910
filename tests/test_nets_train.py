"""Dataset reading and the decoded cache, training steps on a tiny dataset
written by the test, the run files, and resuming after a simulated kill."""
import json
import os

import cv2
import numpy as np
import pytest
import torch

from renderer.errors import InputError
from nets.dataset import CHANNEL_COUNT, cache_folder, layer_span, open_split, read_manifest
from nets.train import (CHECKPOINT_NAME, TrainSettings, evaluate_loss, load_checkpoint, nets_from_checkpoint,
                        read_log, train)

from test_nets_support import make_tiny_dataset

# Tiny tensors: one thread is as fast as two, and does not stall on a shared, busy CPU.
torch.set_num_threads(1)


# The tests that train are marked slow: 0.3-4 s each, and the first training of a process
# pays about 3 s of torch warm-up (make test-fast leaves them out).
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    scenes = make_tiny_dataset(folder)
    return folder, scenes


def test_dataset_reads_back_the_written_layers(tiny):
    folder, scenes = tiny
    data = open_split(folder, "train", progress=False)
    assert len(data) == 6 and data.layers.shape == (6, CHANNEL_COUNT, 32, 32)
    assert data.names == [f"scenes/{k:06d}.exr" for k in range(6)]
    batch = data.batch([4, 1], ["B", "Sdiffn", "Rspec", "sh"])
    for row, k in enumerate((4, 1)):
        layers = scenes[k]["layers"]
        assert np.allclose(batch["B"][row], np.moveaxis(layers["B"], -1, 0), rtol=1e-3, atol=1e-4)
        assert np.allclose(batch["Sdiffn"][row, 6, 0], layers["Sdiffn_sh6"][..., 0], rtol=1e-3, atol=1e-5)
        assert np.allclose(batch["Rspec"][row, 2], np.moveaxis(layers["Rspec_sh2"], -1, 0), rtol=1e-3, atol=1e-5)
        assert np.allclose(batch["sh"][row], scenes[k]["sh"], rtol=1e-6)
    assert batch["Rspec"].shape == (2, 9, 3, 32, 32)


def test_cache_is_reused_and_rebuilt_when_a_scene_changes(tiny, tmp_path):
    folder, _ = tiny
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns(".neucomp-cache"))
    open_split(copy, "test", progress=False)
    npy = cache_folder(copy) / "test.npy"
    first = npy.stat().st_mtime_ns
    open_split(copy, "test", progress=False)
    assert npy.stat().st_mtime_ns == first  # memory-mapped, not decoded again
    manifest = read_manifest(copy)
    other = copy / manifest.split["train"][0]
    test_scene = copy / manifest.split["test"][0]
    shutil.copy(other, test_scene)
    data = open_split(copy, "test", progress=False)
    reference = open_split(copy, "train", progress=False)
    start, stop = layer_span("B")
    assert np.array_equal(data.layers[0, start:stop], reference.layers[0, start:stop])


def _manifest(folder, scenes, complete=True):
    (folder / "manifest.json").write_text(json.dumps({
        "format": "neucomp-dataset", "complete": complete,
        "scenes": [{"index": k, "file": f, "split": s} for k, (f, s) in enumerate(scenes)]}))


def test_manifest_problems_name_the_file(tmp_path):
    with pytest.raises(InputError, match="manifest.json does not exist"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"scenes": []}))
    with pytest.raises(InputError, match="manifest.json is not a Neucomp dataset manifest"):
        read_manifest(tmp_path)
    _manifest(tmp_path, [("a.exr", "training")])
    with pytest.raises(InputError, match=r"manifest.json: scenes\[0\] has split 'training'"):
        read_manifest(tmp_path)
    _manifest(tmp_path, [("a.exr", "train")])
    with pytest.raises(InputError, match="a.exr is listed in .* but does not exist"):
        open_split(tmp_path, "train", progress=False)
    with pytest.raises(InputError, match="split 'test' has no scenes"):
        open_split(tmp_path, "test", progress=False)


def test_a_dataset_still_being_generated_uses_the_scenes_written_so_far(tiny, tmp_path):
    folder, _ = tiny
    import shutil
    shutil.copytree(folder / "scenes", tmp_path / "scenes")
    _manifest(tmp_path, [("scenes/000000.exr", "train"), ("scenes/999999.exr", "train"),
                         ("scenes/000001.exr", "train")], complete=False)
    assert read_manifest(tmp_path).split["train"] == ["scenes/000000.exr", "scenes/000001.exr"]
    assert len(open_split(tmp_path, "train", progress=False)) == 2


def test_incomplete_scene_is_refused_by_name(tmp_path):
    from renderer.layer_stack import write_layer_stack
    (tmp_path / "s").mkdir()
    write_layer_stack(tmp_path / "s" / "x.exr", {"B": np.zeros((4, 4, 3))}, {"sh": [1] + [0] * 8})
    _manifest(tmp_path, [("s/x.exr", "train")])
    with pytest.raises(InputError, match=r"x.exr has no layer 'A'"):
        open_split(tmp_path, "train", progress=False)


def _settings(folder, run, stage, **kw):
    return TrainSettings(data=str(folder), stage=stage, out=str(run), progress=False, **kw)


@pytest.mark.slow
@pytest.mark.parametrize("stage", ["light", "shadow", "e2e"])
def test_a_few_steps_lower_the_loss(tiny, tmp_path, stage):
    folder, _ = tiny
    torch.manual_seed(0)
    run = tmp_path / "run"
    data = open_split(folder, "train", progress=False)
    train(_settings(folder, run, "light", max_steps=1, lr=1e-12))  # same initial weights, written to the run
    before = evaluate_loss(nets_from_checkpoint(load_checkpoint(run / CHECKPOINT_NAME), "x"), data, stage,
                           _settings(folder, run, stage))
    train(_settings(folder, run, stage, max_steps=6, lr=1e-3))
    after = evaluate_loss(nets_from_checkpoint(load_checkpoint(run / CHECKPOINT_NAME), "x"), data, stage,
                          _settings(folder, run, stage))
    assert after < before


@pytest.mark.slow
def test_run_files(tiny, tmp_path):
    folder, _ = tiny
    run = tmp_path / "run"
    result = train(_settings(folder, run, "shadow", max_steps=4, log_every=1, checkpoint_every=2))
    assert [s.stage for s in result.stages] == ["shadow"] and result.stages[0].steps == 4
    config = json.loads((run / "config.json").read_text())
    assert config["arch"]["shadow"]["encoder"] and config["dataset"]["split"] == {"train": 6, "val": 1, "test": 1}
    assert config["optimiser"] == {"name": "Adam", "lr": 1e-4, "betas": [0.9, 0.999]}
    assert config["invocations"][-1]["stage"] == "shadow"
    rows = read_log(run / "log.csv")
    assert [int(r["step"]) for r in rows if r["train_loss"]] == [1, 2, 3, 4]
    assert any(r["val_loss"] for r in rows)
    img = cv2.imread(str(run / "loss.png"))
    assert img is not None and img.shape == (540, 960, 3) and img.min() < 128  # something is drawn
    ckpt = load_checkpoint(run / CHECKPOINT_NAME)
    assert ckpt["done"] == ["shadow"] and ckpt["current"] is None


@pytest.mark.slow
def test_resume_after_a_kill_continues_from_the_checkpoint(tiny, tmp_path):
    folder, _ = tiny
    full, killed = tmp_path / "full", tmp_path / "killed"
    kw = dict(max_steps=8, checkpoint_every=3, log_every=1, val_every=100, lr=1e-3)
    torch.manual_seed(0)
    train(_settings(folder, full, "shadow", **kw))

    class Kill(Exception):
        pass

    def kill_at_5(stage, step, loss):
        if step == 5:
            raise Kill

    torch.manual_seed(0)
    with pytest.raises(Kill):
        train(_settings(folder, killed, "shadow", **kw), on_step=kill_at_5)
    ckpt = load_checkpoint(killed / CHECKPOINT_NAME)
    assert ckpt["current"]["stage"] == "shadow" and ckpt["current"]["step"] == 3
    seen = []
    train(_settings(folder, killed, "shadow", resume=True, **kw), on_step=lambda st, k, v: seen.append(k))
    assert seen == [4, 5, 6, 7, 8]  # continued after the checkpoint, not from the start
    a = nets_from_checkpoint(load_checkpoint(full / CHECKPOINT_NAME), "full").state_dict()
    b = nets_from_checkpoint(load_checkpoint(killed / CHECKPOINT_NAME), "killed").state_dict()
    for name in a:
        assert torch.allclose(a[name], b[name], atol=1e-6), name
    steps = [int(r["step"]) for r in read_log(killed / "log.csv") if r["train_loss"]]
    assert steps == list(range(1, 9))  # rows logged after the checkpoint were dropped, then logged again
    # Nothing left to resume:
    assert "nothing to resume" in train(_settings(folder, killed, "shadow", resume=True, **kw)).message


@pytest.mark.slow
def test_resume_removes_the_temporary_of_a_checkpoint_write_killed_by_sigkill(tiny, tmp_path):
    from renderer.atomic import temporary_name

    folder, _ = tiny
    run = tmp_path / "run"
    kw = dict(max_steps=2, checkpoint_every=1, log_every=1, val_every=100, lr=1e-3)
    train(_settings(folder, run, "shadow", max_steps=1, checkpoint_every=1, log_every=1, val_every=100))
    stale = run / temporary_name(CHECKPOINT_NAME)
    stale.write_bytes(b"")                  # a SIGKILL during torch.save leaves this
    legacy = run / f".{CHECKPOINT_NAME}.k3j4h5g6{os.path.splitext(CHECKPOINT_NAME)[1]}"
    legacy.write_bytes(b"")                 # the same, named by the earlier mkstemp version
    train(_settings(folder, run, "shadow", resume=True, **kw))
    assert not stale.exists() and not legacy.exists()
    assert not [p.name for p in run.iterdir() if p.name.startswith(".")]


@pytest.mark.slow
def test_resume_of_another_stage_is_refused(tiny, tmp_path):
    folder, _ = tiny
    run = tmp_path / "run"
    train(_settings(folder, run, "light", max_steps=1))
    with pytest.raises(InputError, match="resume it with that stage"):
        train(_settings(folder, run, "mask", resume=True, max_steps=1))


def _weights_changed_by(folder, run, stage, **kw) -> set[str]:
    """The state-dict keys that 2 steps of ``stage`` change, from a 1-step, lr 1e-12 start."""
    torch.manual_seed(0)
    train(_settings(folder, run, "light", max_steps=1, lr=1e-12))
    before = nets_from_checkpoint(load_checkpoint(run / CHECKPOINT_NAME), "x").state_dict()
    train(_settings(folder, run, stage, max_steps=2, lr=1e-3, **kw))
    after = nets_from_checkpoint(load_checkpoint(run / CHECKPOINT_NAME), "x").state_dict()
    return {k for k in before if not torch.equal(before[k], after[k])}


@pytest.mark.slow
def test_mask_stage_trains_only_the_mask_head(tiny, tmp_path):
    folder, _ = tiny
    changed = _weights_changed_by(folder, tmp_path / "run", "mask")
    assert changed and all(k.startswith("roughness.mask_head.") for k in changed)


@pytest.mark.slow
def test_a_frozen_network_keeps_its_weights_end_to_end(tiny, tmp_path):
    folder, _ = tiny
    run = tmp_path / "run"
    changed = _weights_changed_by(folder, run, "e2e", freeze=("light",))
    assert {k.split(".")[0] for k in changed} == {"roughness", "shadow", "reflection"}
    with pytest.raises(InputError, match="nothing to train"):
        train(_settings(folder, run, "light", max_steps=1, freeze=("light",)))
    with pytest.raises(InputError, match="--freeze 'lights'"):
        train(_settings(folder, run, "e2e", max_steps=1, freeze=("lights",)))


def test_corrupt_checkpoint_is_named(tmp_path):
    bad = tmp_path / CHECKPOINT_NAME
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="checkpoint.pt is not a readable Neucomp checkpoint"):
        load_checkpoint(bad)


def test_bad_options(tiny, tmp_path):
    folder, _ = tiny
    with pytest.raises(InputError, match="unknown stage"):
        train(_settings(folder, tmp_path / "r", "everything"))
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="no CUDA"):
            train(_settings(folder, tmp_path / "r", "light", device="cuda"))
    assert not os.path.exists(tmp_path / "r" / CHECKPOINT_NAME)
