"""The real application under an X server (Xvfb, the xcb platform), in a
subprocess: it opens the demo, evaluates it, saves a screenshot of the main
window and quits.  With NEUCOMP_WRITE_SCREENSHOT=1 the screenshot is also
written to docs/screenshot.png (for the README)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.gui, pytest.mark.gl, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.xvfb
def test_real_window_under_xvfb_is_not_blank(tmp_path):
    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run is not installed (Debian package xvfb)")
    shot = tmp_path / "screenshot.png"
    env = dict(os.environ, QT_QPA_PLATFORM="xcb", NEUCOMP_SCREENSHOT=str(shot),
               NEUCOMP_STATE_DIR=str(tmp_path / "state"), PYOPENGL_PLATFORM="egl")
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", sys.executable, "-m", "app.main",
                           "--demo"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert shot.exists(), proc.stderr[-2000:]
    import cv2
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[0] >= 600 and img.shape[1] >= 1000
    # not blank: many colours and real contrast (the photo in the viewer, the dark panels)
    assert img.std() > 20
    assert len(np.unique(img.reshape(-1, 3)[::7], axis=0)) > 2000
    # the viewer shows the photo: its area is brighter and more varied than the dark panels
    h, w = img.shape[:2]
    viewer = img[h // 8: h // 2, w // 16: w // 2]
    assert viewer.std() > 25
    if os.environ.get("NEUCOMP_WRITE_SCREENSHOT") == "1":
        (ROOT / "docs").mkdir(exist_ok=True)
        shutil.copyfile(shot, ROOT / "docs" / "screenshot.png")
