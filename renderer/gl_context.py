"""The process's one headless EGL context and the small OpenGL helpers its users share
(framebuffers, programs, read-back, projections).

Thread affinity: each thread gets its own EGL context on its first call of
:func:`shared_context` (the app renders on its evaluation thread, tests and
batch replay on theirs); a GL owner's calls (rendering, resizing, deleting)
must happen on the thread that made it, and calls from any other thread raise
``RuntimeError``.  The contexts live until the process ends.  Do not use ``pyrender.OffscreenRenderer`` in the same process:
its ``delete()`` calls ``eglTerminate`` on the EGL display that all contexts
of the process share, after which this module's context is dead
(``eglMakeCurrent`` fails with ``EGL_BAD_DISPLAY``; measured).
"""
from __future__ import annotations

import math
import os
import threading

import numpy as np

from .errors import InputError

import pyrender  # noqa: E402,F401  (PYOPENGL_PLATFORM is set by renderer/__init__)
from OpenGL import GL as gl

_context_lock = threading.Lock()
_contexts: dict[int, object] = {}   # threading.get_ident() -> pyrender EGLPlatform


def shared_context():
    """Create (on its first call) and make current the calling thread's headless EGL context.

    Each thread that renders has its own context (the app's evaluation thread, a test's
    main thread, a batch worker): GL objects belong to the context, so a
    :class:`GLOwner` must be used on the thread that made it (:meth:`GLOwner._check_thread`).

    Returns
    -------
    platform : pyrender.platforms.egl.EGLPlatform
        The context wrapper; it is current on the calling thread on return.

    Raises
    ------
    RuntimeError
        Without ``PYOPENGL_PLATFORM=egl``, or when the context is lost.
    """
    tid = threading.get_ident()
    with _context_lock:
        platform = _contexts.get(tid)
        if platform is None:
            if os.environ.get("PYOPENGL_PLATFORM") != "egl":
                raise RuntimeError(
                    "gl_float needs PYOPENGL_PLATFORM=egl before pyrender is "
                    "imported (renderer/__init__.py sets it)")
            from pyrender.platforms import egl
            device = egl.get_device_by_index(
                int(os.environ.get("EGL_DEVICE_ID", "0")))
            platform = egl.EGLPlatform(1, 1, device=device)
            platform.init_context()
            _contexts[tid] = platform
    try:
        platform.make_current()
    except Exception as e:
        raise RuntimeError(
            "the EGL context is lost (was eglTerminate called, e.g. by "
            "pyrender.OffscreenRenderer.delete()?)") from e
    return platform


class GLOwner:
    """Owners of GL objects: leaving a ``with`` block calls :meth:`delete`
    (garbage collection may run on another thread, so it never frees them)."""

    def _bind_thread(self) -> None:
        """Record the thread whose EGL context holds this owner's GL objects."""
        self._gl_thread = threading.get_ident()

    def _check_thread(self) -> None:
        """RuntimeError when called from another thread than the one that made the owner."""
        made = getattr(self, "_gl_thread", None)
        if made is not None and made != threading.get_ident():
            raise RuntimeError(
                f"OpenGL calls must happen on the thread that made this {type(self).__name__} "
                f"(thread id {made}); this is thread {threading.get_ident()}: its GL objects live "
                f"in that thread's EGL context")

    def delete(self) -> None:  # pragma: no cover - every owner defines it
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.delete()
        return False


def _check_size(width, height) -> tuple[int, int]:
    w, h = int(width), int(height)
    if w < 1 or h < 1 or w > 16384 or h > 16384:
        raise InputError(f"image size {width}x{height}: must be 1..16384 px")
    return w, h


def _set_draw_state(width, height, cull_back_faces):
    gl.glViewport(0, 0, width, height)
    gl.glEnable(gl.GL_DEPTH_TEST)
    gl.glDepthMask(gl.GL_TRUE)
    gl.glDepthFunc(gl.GL_LESS)
    gl.glDepthRange(0.0, 1.0)
    gl.glDisable(gl.GL_BLEND)
    gl.glDisable(gl.GL_MULTISAMPLE)
    gl.glPolygonMode(gl.GL_FRONT_AND_BACK, gl.GL_FILL)
    gl.glClearColor(0.0, 0.0, 0.0, 0.0)
    gl.glClearDepth(1.0)
    if cull_back_faces:
        gl.glEnable(gl.GL_CULL_FACE)
        gl.glCullFace(gl.GL_BACK)
    else:
        gl.glDisable(gl.GL_CULL_FACE)


#: Framebuffer sizes are rounded up to this many pixels (see :func:`buffer_size`).
BUFFER_QUANTUM = 32
#: A framebuffer that must grow (or shrink) is made this much larger than the draw needs.
BUFFER_HEADROOM = 1.25


def buffer_size(width: int, height: int, current: tuple[int, int]) -> tuple[int, int]:
    """The framebuffer size for a ``width`` x ``height`` draw, given the ``current`` one.

    A side keeps its current size while that is between the need (rounded up
    to :data:`BUFFER_QUANTUM`) and twice it; otherwise it becomes
    :data:`BUFFER_HEADROOM` times the need, rounded up, so that an object
    that grows a little from frame to frame (turning, coming closer) does not
    reallocate every frame: a new framebuffer costs as much as several draws.
    """
    def rounded(n: float) -> int:
        return -(-int(math.ceil(n)) // BUFFER_QUANTUM) * BUFFER_QUANTUM

    out = []
    for n, cur in zip((width, height), current):
        need = rounded(n)
        out.append(cur if need <= cur <= 2 * need else rounded(BUFFER_HEADROOM * n))
    return out[0], out[1]


def compile_program(vertex: str, fragment: str) -> int:
    """Compile and link a GLSL program from vertex and fragment sources."""
    from OpenGL.GL import shaders
    return shaders.compileProgram(shaders.compileShader(vertex, gl.GL_VERTEX_SHADER),
                                  shaders.compileShader(fragment, gl.GL_FRAGMENT_SHADER), validate=False)


def float_framebuffer(width: int, height: int, n_targets: int, depth: bool) -> tuple[int, list[int]]:
    """A complete framebuffer of ``n_targets`` ``GL_RGBA32F`` renderbuffers, plus a
    ``GL_DEPTH_COMPONENT32F`` one (last in the list) when ``depth``: (fb, renderbuffers)."""
    rbs = [int(rb) for rb in np.atleast_1d(gl.glGenRenderbuffers(n_targets + int(depth)))]
    for i, rb in enumerate(rbs):
        fmt = gl.GL_DEPTH_COMPONENT32F if depth and i == n_targets else gl.GL_RGBA32F
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rb)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, width, height)
    fb = gl.glGenFramebuffers(1)
    _attach(fb, rbs[:n_targets], rbs[n_targets] if depth else None)
    return fb, rbs


def delete_framebuffer(fb: int, rbs: list[int]) -> None:
    """Free a framebuffer of :func:`float_framebuffer` and its renderbuffers."""
    gl.glDeleteFramebuffers(1, [fb])
    gl.glDeleteRenderbuffers(len(rbs), rbs)


def _attach(fb, color_rbs, depth_rb):
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fb)
    for i, rb in enumerate(color_rbs):
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER,
                                     gl.GL_COLOR_ATTACHMENT0 + i,
                                     gl.GL_RENDERBUFFER, rb)
    if depth_rb is not None:
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT,
                                     gl.GL_RENDERBUFFER, depth_rb)
    status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
    if status != gl.GL_FRAMEBUFFER_COMPLETE:
        raise RuntimeError(f"float framebuffer incomplete (status {status:#x})")


def _read_pixels_into(buf: np.ndarray, fmt, y0: int = 0) -> None:
    """Read the bound read buffer as float32 into contiguous (H, W, C) ``buf``,
    from GL row ``y0`` up, in GL's row order (row 0 at the bottom)."""
    h, w = buf.shape[:2]
    gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
    gl.glReadPixels(0, y0, w, h, fmt, gl.GL_FLOAT, buf)


def _read_pixels(w: int, h: int, fmt, channels: int) -> np.ndarray:
    """Read the bound read buffer as float32 (H, W, C), row 0 at the top."""
    buf = np.empty((h, w, channels), np.float32)
    _read_pixels_into(buf, fmt)
    return np.ascontiguousarray(buf[::-1])


def _linear_depth(z_buffer, znear, zfar) -> np.ndarray:
    """pyrender's conversion of window depth in [0, 1] to linear depth."""
    depth = np.zeros_like(z_buffer)
    hit = z_buffer < 1.0
    ndc = 2.0 * z_buffer[hit] - 1.0
    if zfar is None:
        depth[hit] = 2.0 * znear / (1.0 - ndc)
    else:
        depth[hit] = 2.0 * znear * zfar / (zfar + znear - ndc * (zfar - znear))
    return depth


def _view_projection(pose, camera, width, height) -> np.ndarray:
    pose = np.asarray(pose, np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise InputError(f"camera pose: need a finite 4x4 matrix, got shape "
                         f"{pose.shape}")
    proj = np.asarray(camera.get_projection_matrix(width=width, height=height),
                      np.float64)
    return (proj @ np.linalg.inv(pose)).astype(np.float32)
