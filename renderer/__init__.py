"""Rendering side of Neucomp: SH math, image and layer-stack I/O, camera,
objects, PRT precomputation and real-time layers.  Never imports Qt."""
import os as _os

# Headless OpenGL through EGL (Mesa llvmpipe) and OpenCV's EXR codec must be
# chosen before pyrender / cv2 are first imported.
_os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
_os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
