"""Rendering side of Neucomp: SH math, image and layer-stack I/O, camera,
objects, PRT precomputation and real-time layers.  Never imports Qt."""
import os as _os

# Headless OpenGL through EGL (Mesa llvmpipe) and OpenCV's EXR codec must be
# chosen before pyrender / cv2 are first imported.
_os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
_os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
# llvmpipe's rasteriser threads (read when EGL starts): a frame keeps two
# threads busy (the GL thread and the renderer's helper, renderer.realtime),
# so the rasteriser gets the other cores.  On two cores it rasterises on the
# GL thread itself: a 20k-face frame 18 -> 14 ms, large objects within 3 %
# (README, performance).  LP_NUM_THREADS set by the user wins.
_os.environ.setdefault("LP_NUM_THREADS", str(max(0, (_os.cpu_count() or 2) - 2)))
