"""A drag's proxy frames come from the engine's own process (nodes.engine_process) in the real
window on the default graph, and are the frames this process makes."""
from __future__ import annotations

import pytest

from nodes.engine_process import enabled
from resources import RESOURCES_DIR
from test_app_support import WINDOW_SCRIPT_START, run_window_script

DEFAULT = RESOURCES_DIR / "graphs" / "default.json"

_SCRIPT = WINDOW_SCRIPT_START + r"""
from nodes.evaluate import proxy_picture
from app.evaluation import ENGINE_AFTER_FRAMES
from app.viewer import MOVE_INTERVAL_MS
from PySide6.QtTest import QTest
geo = canvas.geometry_size()
cam = w.placement.camera()
x0, y0, _, _ = w.placement.object_position()
out = {"proxy_on": w.proxy_while_dragging, "drags": []}

def frame_a_move():
    # the viewer applies a drag's moves at most MOVE_INTERVAL_MS apart: a move sooner than that
    # after the last joins the next one, so where frames are quicker than the interval a drag
    # of N moves made fewer frames (and too few to start the engine process)
    idle()
    QTest.qWait(MOVE_INTERVAL_MS + 5)
    idle()

def one_drag(dx, moves=8):
    frames = []
    w.service.result_ready.connect(frames.append)
    x, y, _, _ = w.placement.object_position()
    def at(t):
        px = cam.world_to_pixel(np.array([x + dx * t, y, 0.0]), *geo)[0]
        return lambda: canvas.photo_to_widget(float(px[0]), float(px[1]))
    steps = w.doc.undo_stack.count()
    drag(canvas, [at(t) for t in np.linspace(0.0, 1.0, moves)], between=frame_a_move)
    idle()
    w.service.result_ready.disconnect(frames.append)
    return frames, w.doc.undo_stack.count() - steps

frames, steps = one_drag(60.0, 6)          # a short drag does not start the engine process
out["short"] = {"remote": sum(f.remote for f in frames), "engine": w.service.worker.engine is not None}
frames, steps = one_drag(150.0, ENGINE_AFTER_FRAMES + 4)          # a longer one does
out["drags"].append({"remote": sum(f.remote for f in frames), "steps": steps, "frames": len(frames)})
out["ready"] = w.service.worker.wait_engine(300)
# The worker evaluates a frame itself whenever the child is busy (priming after a full
# evaluation, say): on a loaded machine one drag may find it so throughout; try up to three.
for attempt in range(3):
    w.service.worker.wait_engine(300)
    frames, steps = one_drag(-150.0 if attempt % 2 == 0 else 150.0)
    remote = [f for f in frames if f.remote and not f.full]
    if len(remote) >= 3:
        break
eng = w.service.worker.engine
from renderer.frame_buffers import FRAMES
out["reserved"] = FRAMES.reserved   # the release's frame's buffers, made during the drag
out["attempts"] = attempt + 1
out["engine"] = {"alive": eng is not None and eng.alive, "frames": eng.frames if eng is not None else None,
                 "errors": [f.error for f in frames if f.error][:3]}
out["drags"].append({"remote": len(remote), "steps": steps, "frames": len(frames),
                     "scales": sorted({f.proxy for f in remote}),
                     "shown_last": bool(frames) and frames[-1].full})
if not remote:
    print("RESULT " + json.dumps(out))
    sys.exit(0)
# a remote proxy frame against the full-resolution frame of its own graph, evaluated here
f = remote[len(remote) // 2]
got = {}
w.service.run_task([f.primary], f.graph, lambda v, e: got.update(v=v, e=e))
while "v" not in got:
    QApplication.processEvents()
    w.service.wait_idle(1)
assert got["e"] is None, got["e"]
diff = np.abs(np.asarray(f.value) - proxy_picture(np.asarray(got["v"][f.primary]), 2))
out["median_diff"], out["mean_diff"] = float(np.median(diff)), float(diff.mean())
out["moved"] = abs(f.graph.nodes["object"].params["x"] - x0) > 1.0
out["engine_frames"] = w.service.worker.engine.frames
w._status(f)
out["status"] = w.stage_label.toolTip()
print("RESULT " + json.dumps(out))
"""


@pytest.mark.gl
@pytest.mark.slow
@pytest.mark.gui
@pytest.mark.skipif(not enabled(), reason="the engine process is POSIX only")
def test_proxy_drag_frames_come_from_the_engine_process(tmp_path):
    out = run_window_script(_SCRIPT, DEFAULT, tmp_path=tmp_path)
    assert out["proxy_on"] and out["ready"], out          # out says whether the child started
    assert out["short"] == {"remote": 0, "engine": False}
    first, second = out["drags"]
    assert first["steps"] == second["steps"] == 1
    assert second["remote"] >= 3 and second["scales"] == [2], out      # out says what the child did
    assert second["shown_last"]          # the release's full-resolution pass still comes last
    assert out["reserved"] > 0           # its frame buffers were made ahead, while the child drew the drag
    assert out["moved"]
    assert "(engine process)" in out["status"]        # the status bar says where the frame was made
    # the frame the child made is this process's full frame, area-averaged (but at edges)
    assert out["median_diff"] < 1e-4 and out["mean_diff"] < 0.01, out
