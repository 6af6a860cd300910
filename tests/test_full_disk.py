"""A full disk during ``neucomp train`` or ``neucomp export`` (issue 20): one
line naming the reason, exit status 2, the last checkpoint kept and loadable,
no half-written ONNX file."""
from __future__ import annotations

import errno

import pytest

from app import cli
from test_kill_resume import _train_argv, tiny  # noqa: F401  (the 4-scene dataset fixture)

pytestmark = pytest.mark.slow


def _full(*_args, **_kw):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_full_disk_during_train_keeps_the_checkpoint_and_says_so(tiny, tmp_path, monkeypatch, capsys):
    from nets.train import CHECKPOINT_NAME, _Log, load_checkpoint
    run = tmp_path / "run"
    real_flush, calls = _Log.flush, []

    def flush_then_full(self):
        calls.append(1)
        if len(calls) >= 3:          # the disk fills after a checkpoint was written
            _full()
        real_flush(self)

    monkeypatch.setattr(_Log, "flush", flush_then_full)
    code = cli.main(_train_argv(tiny, run))
    err = capsys.readouterr().err
    assert code == 2, err
    assert "No space left on device" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert load_checkpoint(run / CHECKPOINT_NAME)          # the checkpoint survives, whole
    assert not [p.name for p in run.iterdir() if p.name.startswith(".") and ".tmp-" in p.name]


def test_a_full_disk_during_export_writes_no_onnx_file(tiny, tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    argv = _train_argv(tiny, run)
    argv[argv.index("--max-steps") + 1] = "2"
    assert cli.main(argv) == 0
    capsys.readouterr()
    import nets.export as export
    monkeypatch.setattr(export, "update_metadata", _full)     # the file is full just before the rename
    out = tmp_path / "models"
    code = cli.main(["export", str(run), "--out", str(out), "--nets", "light", "--no-real-inputs"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "No space left on device" in err and "Traceback" not in err
    assert not list(out.glob("*.onnx"))
    assert not [p.name for p in out.iterdir() if ".tmp-" in p.name] if out.exists() else True
