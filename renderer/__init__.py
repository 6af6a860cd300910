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
# numpy's OpenBLAS on one thread: the real-time frame already keeps the cores busy (the
# GL thread, its helper, llvmpipe), and OpenBLAS's threads waiting beside them made the
# small products of a frame up to 40x slower (the colour layers of 3 objects at 1280x720
# 44-84 ms against 2 ms; one object's whole frame 28-34 ms against 10-14 ms, measured
# interleaved on 2 cores).  Read when numpy loads OpenBLAS; renderer.blas_threads sets it
# again at run time for a numpy that was loaded first.  NEUCOMP_BLAS_THREADS overrides.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", _os.environ.get("NEUCOMP_BLAS_THREADS", "1"))
