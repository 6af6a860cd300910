"""Exact float32 read-back from OpenGL: pyrender scenes and per-vertex data.

Two paths share one headless EGL context per process:

* :class:`FloatOffscreenRenderer` renders a ``pyrender.Scene`` like
  ``pyrender.OffscreenRenderer``, but into ``GL_RGBA32F`` colour targets read
  back as ``GL_FLOAT`` (pyrender itself allocates 8-bit targets); 4x
  multisampling as in pyrender.  pyrender's shaders still end in
  ``clamp(..., 0, 1)``, so this path is for colours in [0, 1] (shaded
  previews, masks) at float precision instead of 1/255.
* :func:`render_vertex_data` rasterises arbitrary float vertex attributes
  (any sign, any range, any channel count) with a shader program of this
  module that passes them through unclamped, and does not use pyrender's
  shaders at all.  Why not pyrender's ``flat.frag`` with each channel mapped
  affinely into [0, 1] and back:

  - exact: no ``(v - lo) / (hi - lo)`` round trip (which costs float32
    precision relative to the channel's range rather than its value), and no
    clamp to trip over;
  - faster: four data channels per colour attachment (pyrender's alpha must
    stay 1, leaving three), up to eight attachments per pass (multiple render
    targets), geometry uploaded once per call for all passes;
  - coverage comes for free: channel 0 of the first attachment is written as
    the constant 1 and averages to the coverage.

  Anti-aliasing is by supersampling, not multisampling: the image is drawn
  once per sample position of :data:`SAMPLE_PATTERNS` (the projection
  shifted by a sub-pixel offset) into single-sample float targets, and the
  draws are averaged (1/4, 1/8, 1/16 are powers of two: the mean is exact).
  Every sample is therefore interpolated at its own position inside its own
  triangle.  Multisampling shades once per pixel, at the pixel centre, and
  copies that value to all covered samples: at edges that value is
  *extrapolated* outside the triangle (to 5x the vertex range on a test
  sphere), and the ``centroid``/``sample`` qualifiers that fix this in GLSL
  are broken in llvmpipe (Mesa 22.3): an interpolated constant 1 comes back
  as 0.98..1.01.  At the same cost (4 draws at 1x against 1 draw into 4x
  targets plus a resolve: measured within 20 %) supersampling is exact.

  The result is premultiplied by coverage: ``value = mean_s hit_s * v_s`` and
  the background is exactly 0.  Rasterisation and averaging are linear in the
  data, so ``render(v1 + v2) == render(v1) + render(v2)`` up to float32
  rounding, which PRT relighting relies on.  llvmpipe interpolates with
  float32 plane equations, so that rounding grows with the data's screen
  gradient: ~1e-6 of the value for smooth data, up to ~2e-5 of the data's
  magnitude for per-vertex noise on 3-pixel triangles.

Thread affinity: the EGL context is created on the first call and bound to
the thread that made that call; every GL call (rendering, resizing, deleting)
must happen on that thread, and calls from any other thread raise
``RuntimeError``.  The context lives until the process ends.  Do not use
``pyrender.OffscreenRenderer`` in the same process: its ``delete()`` calls
``eglTerminate`` on the EGL display that all contexts of the process share,
after which this module's context is dead (``eglMakeCurrent`` fails with
``EGL_BAD_DISPLAY``; measured).  A pyrender ``Mesh`` can be in one
renderer's GL state at a time (pyrender raises otherwise): give each renderer
its own ``Mesh`` objects.  pyrender reads integer colour lists as 0..255:
write ``baseColorFactor=[1.0, 1.0, 1.0, 1.0]``, not ``[1, 1, 1, 1]``.

Frames: camera pose is a 4x4 camera-to-world matrix, OpenGL camera frame
(looks down -Z, +Y up); meshes are given in world coordinates (millimetres);
images have row 0 at the top.
"""
from __future__ import annotations

import ctypes
import math
import os
import threading
from contextlib import contextmanager

import cv2
import numpy as np

from .errors import InputError

import pyrender  # noqa: E402  (PYOPENGL_PLATFORM is set by renderer/__init__)
from pyrender.constants import RenderFlags
from OpenGL import GL as gl

__all__ = [
    "shared_context",
    "FloatRenderer",
    "FloatOffscreenRenderer",
    "VertexDataRenderer",
    "render_vertex_data",
    "render_coverage",
    "SAMPLE_PATTERNS",
    "DEFAULT_MAX_TARGET_BYTES",
]

_SAMPLES = 4   # multisampling of the pyrender path (pyrender's own choice)
#: Default cap on the colour attachment memory of one data pass (bytes).
DEFAULT_MAX_TARGET_BYTES = 128 * 1024 * 1024

#: Sample positions of the data path, (dx, dy) in pixels from the pixel
#: centre, x right, y up: the standard (Direct3D) multisample patterns on a
#: 1/8 or 1/16 pixel grid; llvmpipe's 4x MSAA uses the same 4 positions, so
#: coverage equals the alpha of the pyrender path (tests compare).
SAMPLE_PATTERNS: dict[int, tuple[tuple[float, float], ...]] = {
    1: ((0.0, 0.0),),
    4: tuple((x / 8, y / 8) for x, y in
             ((-1, -3), (3, -1), (-3, 1), (1, 3))),
    8: tuple((x / 16, y / 16) for x, y in
             ((1, -3), (-1, 3), (5, 1), (-3, -5), (-5, 5), (-7, -1),
              (3, 7), (7, -7))),
    16: tuple((x / 16, y / 16) for x, y in
              ((1, 1), (-1, -3), (-3, 2), (4, -1), (-5, -2), (2, 5), (5, 3),
               (3, -5), (-2, 6), (0, -7), (-4, -6), (-6, 4), (-8, 0),
               (7, -4), (6, 7), (-7, -8))),
}

_context_lock = threading.Lock()
_context = None          # pyrender EGLPlatform
_context_thread = None   # threading.get_ident() of the creating thread


def shared_context():
    """Create (once) and make current the process's headless EGL context.

    Returns
    -------
    platform : pyrender.platforms.egl.EGLPlatform
        The context wrapper; it is current on the calling thread on return.

    Raises
    ------
    RuntimeError
        If called from a thread other than the one that created the context.
    """
    global _context, _context_thread
    with _context_lock:
        if _context is None:
            if os.environ.get("PYOPENGL_PLATFORM") != "egl":
                raise RuntimeError(
                    "gl_float needs PYOPENGL_PLATFORM=egl before pyrender is "
                    "imported (renderer/__init__.py sets it)")
            from pyrender.platforms import egl
            device = egl.get_device_by_index(
                int(os.environ.get("EGL_DEVICE_ID", "0")))
            platform = egl.EGLPlatform(1, 1, device=device)
            platform.init_context()
            _context, _context_thread = platform, threading.get_ident()
        elif threading.get_ident() != _context_thread:
            raise RuntimeError(
                "OpenGL calls must happen on the thread that created the EGL "
                f"context (thread id {_context_thread}); this is thread "
                f"{threading.get_ident()}")
    try:
        _context.make_current()
    except Exception as e:
        raise RuntimeError(
            "the shared EGL context is lost (was eglTerminate called, e.g. by "
            "pyrender.OffscreenRenderer.delete()?)") from e
    return _context


# ---------------------------------------------------------------------------
# pyrender scenes into float targets
# ---------------------------------------------------------------------------

class GLOwner:
    """Owners of GL objects: leaving a ``with`` block calls :meth:`delete`
    (garbage collection may run on another thread, so it never frees them)."""

    def delete(self) -> None:  # pragma: no cover - every owner defines it
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.delete()
        return False


class FloatRenderer(pyrender.renderer.Renderer):
    """pyrender's renderer with ``GL_RGBA32F`` colour targets and float read-back.

    Only the main (offscreen) framebuffer differs from pyrender 0.1.45: both the
    plain and the 4x multisampled colour renderbuffers are ``GL_RGBA32F`` and
    the colour buffer is read as ``GL_FLOAT``.  Needs a current GL context.
    """

    def _configure_main_framebuffer(self):
        w, h = self.viewport_width, self.viewport_height
        if self._main_fb is not None and self._main_fb_dims != (w, h):
            self._delete_main_framebuffer()
        if self._main_fb is not None:
            return
        self._main_cb, self._main_db = gl.glGenRenderbuffers(2)
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, self._main_cb)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_RGBA32F, w, h)
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, self._main_db)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24,
                                 w, h)
        self._main_fb = gl.glGenFramebuffers(1)
        _attach(self._main_fb, [self._main_cb], self._main_db)

        self._main_cb_ms, self._main_db_ms = gl.glGenRenderbuffers(2)
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, self._main_cb_ms)
        gl.glRenderbufferStorageMultisample(gl.GL_RENDERBUFFER, _SAMPLES,
                                            gl.GL_RGBA32F, w, h)
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, self._main_db_ms)
        gl.glRenderbufferStorageMultisample(gl.GL_RENDERBUFFER, _SAMPLES,
                                            gl.GL_DEPTH_COMPONENT24, w, h)
        self._main_fb_ms = gl.glGenFramebuffers(1)
        _attach(self._main_fb_ms, [self._main_cb_ms], self._main_db_ms)
        self._main_fb_dims = (w, h)

    def _read_main_framebuffer(self, scene, flags):
        w, h = self._main_fb_dims
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self._main_fb_ms)
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self._main_fb)
        gl.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h,
                             gl.GL_COLOR_BUFFER_BIT, gl.GL_NEAREST)
        gl.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h,
                             gl.GL_DEPTH_BUFFER_BIT, gl.GL_NEAREST)
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self._main_fb)

        depth = _read_pixels(w, h, gl.GL_DEPTH_COMPONENT, 1)[..., 0]
        cam = scene.main_camera_node.camera
        depth = _linear_depth(depth, cam.znear, cam.zfar)
        if flags & RenderFlags.DEPTH_ONLY:
            return depth
        gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
        color = _read_pixels(w, h, gl.GL_RGBA, 4)
        if not flags & RenderFlags.RGBA:
            color = color[..., :3]
        return color, depth


class FloatOffscreenRenderer(GLOwner):
    """Offscreen renderer of pyrender scenes with float32 colour read-back.

    Like ``pyrender.OffscreenRenderer`` (EGL), but colour comes back as
    float32 instead of uint8, and the EGL context is the process's shared one
    (see :func:`shared_context` for thread affinity).  Usable as a context
    manager; :meth:`delete` frees this renderer's GL objects.

    Parameters
    ----------
    width, height : int
        Viewport size in pixels (>= 1).
    point_size : float, optional
        Size of rendered points in pixels.
    """

    def __init__(self, width: int, height: int, point_size: float = 1.0):
        self._width, self._height = _check_size(width, height)
        self._point_size = float(point_size)
        shared_context()
        self._renderer = FloatRenderer(self._width, self._height,
                                       self._point_size)

    @property
    def width(self) -> int:
        """Viewport width in pixels."""
        return self._width

    @property
    def height(self) -> int:
        """Viewport height in pixels."""
        return self._height

    def resize(self, width: int, height: int) -> None:
        """Change the viewport size; the framebuffers follow on the next render.

        Parameters
        ----------
        width, height : int
            New viewport size in pixels (>= 1).
        """
        self._width, self._height = _check_size(width, height)

    def render_float(self, scene, flags=RenderFlags.NONE):
        """Render a pyrender scene and read colour back as float32.

        Parameters
        ----------
        scene : pyrender.Scene
            The scene, with a main camera node (pose camera-to-world, OpenGL
            frame).
        flags : int, optional
            ``pyrender.RenderFlags``; ``OFFSCREEN`` and ``RGBA`` are added.
            ``DEPTH_ONLY`` is not accepted (use the depth this returns).

        Returns
        -------
        color : (H, W, 4) float32
            Colour and alpha as the shaders wrote them, after the 4x
            multisample resolve (so edges are coverage-weighted blends with
            ``scene.bg_color``); row 0 at the top.  pyrender's shaders clamp
            to [0, 1].
        depth : (H, W) float32
            Linear depth along the optical axis (scene units, millimetres),
            0 where nothing was drawn; at partially covered pixels it is one
            sample's depth (the resolve does not average depth).
        """
        if self._renderer is None:
            raise RuntimeError("FloatOffscreenRenderer used after delete()")
        if flags & RenderFlags.DEPTH_ONLY:
            raise ValueError("render_float does not take DEPTH_ONLY")
        shared_context()
        r = self._renderer
        r.viewport_width, r.viewport_height = self._width, self._height
        r.point_size = self._point_size
        flags = flags | RenderFlags.OFFSCREEN | RenderFlags.RGBA
        color, depth = r.render(scene, flags)
        return color, depth

    def delete(self) -> None:
        """Free this renderer's GL objects (the shared context stays)."""
        if self._renderer is not None:
            shared_context()
            self._renderer.delete()
            self._renderer = None


# ---------------------------------------------------------------------------
# arbitrary per-vertex float data, unclamped
# ---------------------------------------------------------------------------

def _data_shaders(n: int, coverage: bool) -> tuple[str, str]:
    """GLSL for a pass-through of ``n`` vec4 attributes into ``n`` targets;
    with ``coverage`` the first channel is the constant 1 instead (an
    interpolated constant is not exactly 1 under perspective)."""
    vs = ["#version 330 core",
          "layout(location = 0) in vec3 position;",
          "uniform mat4 PV;"]
    fs = ["#version 330 core"]
    for i in range(n):
        vs += [f"layout(location = {i + 1}) in vec4 a{i};",
               f"out vec4 v{i};"]
        fs += [f"in vec4 v{i};",
               f"layout(location = {i}) out vec4 o{i};"]
    vs += ["void main() {", "  gl_Position = PV * vec4(position, 1.0);"]
    vs += [f"  v{i} = a{i};" for i in range(n)] + ["}"]
    fs += ["void main() {"] + [f"  o{i} = v{i};" for i in range(n)]
    if coverage:
        fs += ["  o0.x = 1.0;"]
    fs += ["}"]
    return "\n".join(vs) + "\n", "\n".join(fs) + "\n"


class VertexDataRenderer(GLOwner):
    """Rasteriser of float vertex attributes into float images (see module doc).

    Owns a single-sample framebuffer of up to eight ``GL_RGBA32F``
    attachments and a ``GL_DEPTH_COMPONENT32F`` depth buffer in the shared EGL
    context; they are freed by :meth:`delete` (or leaving a ``with`` block),
    not by garbage collection, which may run on another thread.

    Parameters
    ----------
    width, height : int
        Image size in pixels (>= 1).
    samples : int, optional
        Anti-aliasing samples per pixel, a key of :data:`SAMPLE_PATTERNS`
        (1, 4, 8 or 16); 1 samples the pixel centre only.
    max_target_bytes : int, optional
        Cap on the colour attachment memory; it sets how many attachments
        (4 channels, ``W*H*16`` bytes each) one pass draws: at least 1, at
        most ``GL_MAX_DRAW_BUFFERS`` (8).
    """

    def __init__(self, width: int, height: int, samples: int = 4,
                 max_target_bytes: int = DEFAULT_MAX_TARGET_BYTES):
        self._width, self._height = _check_size(width, height)
        if samples not in SAMPLE_PATTERNS:
            raise InputError(f"samples = {samples}: must be one of "
                             f"{sorted(SAMPLE_PATTERNS)}")
        self._samples = int(samples)
        self._max_target_bytes = int(max_target_bytes)
        shared_context()
        self._max_targets = min(
            8, int(gl.glGetIntegerv(gl.GL_MAX_DRAW_BUFFERS)),
            int(gl.glGetIntegerv(gl.GL_MAX_VERTEX_ATTRIBS)) - 1)
        self._programs: dict[tuple[int, bool], int] = {}
        self._fbo = None     # (dims, n_targets, fb, renderbuffers)
        self._triangles = TriangleBuffers()
        self._deleted = False

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return self._width

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return self._height

    @property
    def samples(self) -> int:
        """Anti-aliasing samples per pixel."""
        return self._samples

    @property
    def targets_per_pass(self) -> int:
        """Colour attachments (4 channels each) drawn per pass at this size."""
        per_target = self._width * self._height * 16
        return max(1, min(self._max_targets,
                          self._max_target_bytes // per_target))

    def resize(self, width: int, height: int) -> None:
        """Change the image size; the framebuffers follow on the next render.

        Parameters
        ----------
        width, height : int
            New image size in pixels (>= 1).
        """
        self._width, self._height = _check_size(width, height)

    def render(self, meshes, pose, camera, values_per_vertex=None, *,
               cull_back_faces: bool = False, region: tuple[int, int] | None = None,
               downsample: int = 1):
        """Rasterise per-vertex float data; see :func:`render_vertex_data`.

        ``region = (rw, rh)`` renders and reads back only the image's top-left
        ``rw × rh`` pixels: the results are (rh, rw, ...), that corner of a
        full render.  For a ``pyrender.IntrinsicsCamera`` (pixel units) the
        projection is the region's own, so the result does not depend on the
        buffer's size (and agrees with the full render's corner to rounding:
        a sample right on an edge may fall the other way); other cameras span
        the whole buffer and give that corner exactly.  A caller that keeps a
        buffer larger than this frame needs does not pay for clearing and
        reading the rest.

        ``downsample = 2`` averages 2 x 2 pixel blocks of the result (ordered
        supersampling: render at twice the size): the results are
        (rh / 2, rw / 2, ...), ``rw`` and ``rh`` must be even.  Each block's
        mean is a sum of 4 floats times 1/4 (``cv2.INTER_AREA``), so the
        coverage stays an exact multiple of 1/4.
        """
        if self._deleted:
            raise RuntimeError("VertexDataRenderer used after delete()")
        tb = self._triangles
        if tb.holds(meshes):        # the same read-only triangles as the last frame
            positions = indices = None
            n_vertices, n_indices = tb.counts
        else:
            positions, indices = _gather_geometry(meshes)
            n_vertices, n_indices = len(positions), len(indices)
        values = _gather_values(values_per_vertex, n_vertices)
        k = values.shape[1]
        w, h = self._width, self._height
        rw, rh = (w, h) if region is None else (int(region[0]), int(region[1]))
        if not (1 <= rw <= w and 1 <= rh <= h):
            raise InputError(f"region {rw}x{rh} is not inside the {w}x{h} buffer")
        if downsample not in (1, 2) or rw % downsample or rh % downsample:
            raise InputError(f"downsample {downsample!r}: must be 1, or 2 with an even region (got {rw}x{rh})")
        if (rw, rh) != (w, h) and isinstance(camera, pyrender.IntrinsicsCamera):
            # A camera in pixels gets the region's own projection and viewport (the
            # same pixels): the frame does not depend on the size earlier frames left.
            view_w, view_h, y_read = rw, rh, 0
        else:   # the camera spans the buffer; the region is its top rows, GL's last ones
            view_w, view_h, y_read = w, h, h - rh
        pv = _view_projection(pose, camera, view_w, view_h)
        jittered = [_jitter(pv, dx, dy, view_w, view_h)
                    for dx, dy in SAMPLE_PATTERNS[self._samples]]

        # Slot 0 is written as the constant 1 by the shader (it sums to the
        # coverage); slots 1..K carry the data; padded to whole vec4
        # attributes / colour attachments.
        n_vec4 = (k + 1 + 3) // 4
        slots = np.zeros((n_vertices, 4 * n_vec4), np.float32)
        slots[:, 1:k + 1] = values
        if n_indices == 0:
            return (np.zeros((rh // downsample, rw // downsample, k), np.float32),
                    np.zeros((rh // downsample, rw // downsample), np.float32))

        shared_context()
        per_pass = min(self.targets_per_pass, n_vec4)
        fb = self._framebuffer(per_pass)
        # One contiguous plane per attachment, bottom row first as GL reads;
        # flipped and interleaved in a single copy at the end.
        acc = np.empty((n_vec4, rh, rw, 4), np.float32)
        plane = np.empty((rh, rw, 4), np.float32)
        with tb.bound(positions, indices, slots, source=meshes):
            _set_draw_state(view_w, view_h, cull_back_faces)
            if (rw, rh) != (w, h):
                gl.glEnable(gl.GL_SCISSOR_TEST)
                gl.glScissor(0, y_read, rw, rh)
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fb)

            for first in range(0, n_vec4, per_pass):
                n = min(per_pass, n_vec4 - first)
                program = self._program(n, first == 0)
                gl.glUseProgram(program)
                pv_location = gl.glGetUniformLocation(program, "PV")
                for i in range(self._max_targets):
                    if i < n:
                        gl.glEnableVertexAttribArray(i + 1)
                        gl.glVertexAttribPointer(
                            i + 1, 4, gl.GL_FLOAT, gl.GL_FALSE, 16 * n_vec4,
                            ctypes.c_void_p(16 * (first + i)))
                    else:
                        gl.glDisableVertexAttribArray(i + 1)
                gl.glDrawBuffers(n, [gl.GL_COLOR_ATTACHMENT0 + i
                                     for i in range(n)])
                for s, pv_s in enumerate(jittered):
                    gl.glUniformMatrix4fv(pv_location, 1, gl.GL_TRUE, pv_s)
                    gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
                    gl.glDrawElements(gl.GL_TRIANGLES, n_indices,
                                      gl.GL_UNSIGNED_INT, ctypes.c_void_p(0))
                    for i in range(n):
                        gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0 + i)
                        if s == 0:
                            _read_pixels_into(acc[first + i], gl.GL_RGBA, y_read)
                        else:
                            _read_pixels_into(plane, gl.GL_RGBA, y_read)
                            acc[first + i] += plane
        # 1/samples is a power of two: the mean is exact.
        if self._samples > 1:
            acc *= np.float32(1.0 / self._samples)
        if downsample == 2:
            acc = np.stack([cv2.resize(plane, (rw // 2, rh // 2), interpolation=cv2.INTER_AREA)
                            .reshape(rh // 2, rw // 2, 4) for plane in acc])
            rh, rw = rh // 2, rw // 2
        upright = acc[:, ::-1].transpose(1, 2, 0, 3).reshape(rh, rw, -1)
        return upright[..., 1:k + 1].copy(), acc[0, ::-1, :, 0].copy()

    def delete(self) -> None:
        """Free this renderer's GL objects (the shared context stays)."""
        if self._deleted:
            return
        shared_context()
        self._delete_framebuffers()
        self._triangles.delete()
        for vs_fs_program in self._programs.values():
            gl.glDeleteProgram(vs_fs_program)
        self._programs = {}
        self._deleted = True

    # -- GL object management ------------------------------------------------

    def _program(self, n: int, coverage: bool) -> int:
        if (n, coverage) not in self._programs:
            self._programs[n, coverage] = compile_program(*_data_shaders(n, coverage))
        return self._programs[n, coverage]

    def _framebuffer(self, n_targets: int):
        """A framebuffer of the current size with at least ``n_targets`` attachments (the
        draws select theirs with glDrawBuffers; each RGBA32F attachment is W*H*16 bytes)."""
        dims = (self._width, self._height)
        if self._fbo is not None and self._fbo[0] == dims and self._fbo[1] >= n_targets:
            return self._fbo[2]
        self._delete_framebuffers()
        fb, rbs = float_framebuffer(*dims, n_targets, depth=True)
        self._fbo = (dims, n_targets, fb, rbs)
        return fb

    def _delete_framebuffers(self):
        if self._fbo is None:
            return
        delete_framebuffer(*self._fbo[2:])
        self._fbo = None


_default_data_renderer: VertexDataRenderer | None = None


def _data_renderer(width: int, height: int,
                   samples: int) -> VertexDataRenderer:
    global _default_data_renderer
    r = _default_data_renderer
    if r is None or r.samples != samples:
        if r is not None:
            r.delete()
        r = _default_data_renderer = VertexDataRenderer(width, height, samples)
    else:
        r.resize(width, height)
    return r


def render_vertex_data(meshes, pose, camera, values_per_vertex, width: int,
                       height: int, *, samples: int = 4,
                       cull_back_faces: bool = False):
    """Rasterise arbitrary float per-vertex data into anti-aliased images.

    Triangles are drawn with depth test and no lighting; each channel is
    interpolated perspective-correctly across each triangle, written
    unclamped in float32 and averaged over ``samples`` sample positions per
    pixel (see the module docstring for why this is exact).

    Parameters
    ----------
    meshes : trimesh.Trimesh or sequence of trimesh.Trimesh
        Triangle meshes in world coordinates (millimetres, Z up).
    pose : (4, 4) array_like
        Camera-to-world matrix, OpenGL camera frame (looks down -Z, +Y up).
    camera : pyrender.Camera
        ``PerspectiveCamera`` or ``IntrinsicsCamera``; its
        ``get_projection_matrix(width, height)`` (with its near/far planes)
        is used.
    values_per_vertex : (N, K) array_like, or sequence of (N_m, K) arrays
        Float data, any sign and range, one row per vertex: either one array
        for all meshes' vertices in order, or one 2-D array per mesh.  ``K``
        may be 0; a 1-D array is one channel.
    width, height : int
        Image size in pixels.
    samples : int, optional
        Samples per pixel: 1, 4 (default), 8 or 16 (:data:`SAMPLE_PATTERNS`).
    cull_back_faces : bool, optional
        Skip triangles facing away from the camera (counter-clockwise front).

    Returns
    -------
    values : (H, W, K) float32
        Premultiplied data ``a * v``: the mean over the pixel's samples of
        the data of the nearest surface at each sample, 0 for samples that
        hit nothing (so the background is exactly 0).  Divide by
        ``coverage`` where it is > 0 for straight values.  Row 0 at the top.
    coverage : (H, W) float32
        Anti-aliased coverage ``a``: the fraction of samples that hit a
        triangle, a multiple of ``1 / samples`` in [0, 1].

    Raises
    ------
    InputError
        If the data do not match the vertex count or are not finite.
    """
    return _data_renderer(width, height, samples).render(
        meshes, pose, camera, values_per_vertex,
        cull_back_faces=cull_back_faces)


def render_coverage(meshes, pose, camera, width: int, height: int, *,
                    samples: int = 4,
                    cull_back_faces: bool = False) -> np.ndarray:
    """Anti-aliased coverage (alpha) of meshes seen from a camera.

    Parameters are those of :func:`render_vertex_data`.

    Returns
    -------
    coverage : (H, W) float32
        Fraction of each pixel's samples that hit a triangle, in [0, 1]; row
        0 at the top.
    """
    return _data_renderer(width, height, samples).render(
        meshes, pose, camera, None, cull_back_faces=cull_back_faces)[1]


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def _check_size(width, height) -> tuple[int, int]:
    w, h = int(width), int(height)
    if w < 1 or h < 1 or w > 16384 or h > 16384:
        raise InputError(f"image size {width}x{height}: must be 1..16384 px")
    return w, h


def _jitter(pv, dx, dy, width, height) -> np.ndarray:
    """``pv`` with the image shifted by (-dx, -dy) px, so that the rasteriser's
    pixel-centre sample lands at centre + (dx, dy) (x right, y up)."""
    out = pv.astype(np.float64)
    out[0] -= (2.0 * dx / width) * out[3]
    out[1] -= (2.0 * dy / height) * out[3]
    return out.astype(np.float32)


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


def _frozen(meshes) -> bool:
    """Whether every mesh's vertex and face arrays are read-only numpy arrays
    (then their content cannot change under a cached upload)."""
    try:
        return all(isinstance(a, np.ndarray) and not a.flags.writeable
                   for m in _mesh_list(meshes) for a in (m.vertices, m.faces))
    except (AttributeError, TypeError):
        return False


class TriangleBuffers:
    """A vertex array and its position, attribute and element buffers, kept from frame to frame.

    Creating and deleting GL objects every frame costs about as much as
    drawing a small mesh on llvmpipe, so an owner keeps one of these.  The
    triangles of the last :meth:`bound` call stay uploaded: a caller that
    draws the same read-only geometry again (:meth:`holds`) passes
    ``positions = None`` and only its per-vertex attributes are sent.
    Free with :meth:`delete` (needs the shared context current).
    """

    def __init__(self):
        self._vao = None
        self._buffers = None
        self._source = None        # the meshes whose triangles are uploaded (kept alive here)
        self._counts = (0, 0)      # their vertex and index counts

    def holds(self, meshes) -> bool:
        """Whether ``meshes`` (the same object, with read-only arrays) are the uploaded triangles."""
        return meshes is self._source and _frozen(meshes)

    @property
    def counts(self) -> tuple[int, int]:
        """Vertices and indices of the uploaded triangles."""
        return self._counts

    @contextmanager
    def bound(self, positions: np.ndarray | None, indices: np.ndarray | None,
              attributes: np.ndarray | None = None, source=None):
        """Bind the vertex array, uploading what is given, for one frame's draws.

        ``positions`` (N, 3) float32 go to attribute 0 and ``indices`` (3F,)
        uint32 to the element buffer (``None``: keep the uploaded ones, see
        :meth:`holds`; ``source`` names the meshes they come from);
        ``attributes`` (N, K) float32, if given, go to the buffer left bound as
        ``GL_ARRAY_BUFFER`` (the caller points attributes 1.. into it).  On
        exit the scissor test, program, vertex array and framebuffer are reset.
        """
        if self._vao is None:
            self._vao = gl.glGenVertexArrays(1)
            self._buffers = [int(b) for b in gl.glGenBuffers(3)]
        try:
            gl.glBindVertexArray(self._vao)
            if positions is not None:
                self._source, self._counts = None, (len(positions), len(indices))
                gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._buffers[0])
                gl.glBufferData(gl.GL_ARRAY_BUFFER, positions.nbytes, positions, gl.GL_STATIC_DRAW)
                gl.glEnableVertexAttribArray(0)
                gl.glVertexAttribPointer(0, 3, gl.GL_FLOAT, gl.GL_FALSE, 12, ctypes.c_void_p(0))
                gl.glBindBuffer(gl.GL_ELEMENT_ARRAY_BUFFER, self._buffers[2])
                gl.glBufferData(gl.GL_ELEMENT_ARRAY_BUFFER, indices.nbytes, indices, gl.GL_STATIC_DRAW)
                self._source = source
            if attributes is not None:
                gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self._buffers[1])
                gl.glBufferData(gl.GL_ARRAY_BUFFER, attributes.nbytes, attributes, gl.GL_STREAM_DRAW)
            yield self._vao
        finally:
            gl.glDisable(gl.GL_SCISSOR_TEST)
            gl.glUseProgram(0)
            gl.glBindVertexArray(0)
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)

    def delete(self) -> None:
        """Free the vertex array and buffers."""
        if self._vao is not None:
            gl.glDeleteBuffers(3, self._buffers)
            gl.glDeleteVertexArrays(1, [self._vao])
        self._vao, self._buffers, self._source = None, None, None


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


def _mesh_list(meshes) -> list:
    if hasattr(meshes, "vertices") and hasattr(meshes, "faces"):
        return [meshes]
    return list(meshes)


def _gather_geometry(meshes):
    positions, indices, offset = [], [], 0
    for i, m in enumerate(_mesh_list(meshes)):
        v = np.asarray(m.vertices, np.float32).reshape(-1, 3)
        f = np.asarray(m.faces, np.int64).reshape(-1, 3)
        if not np.all(np.isfinite(v)):
            raise InputError(f"mesh {i}: vertex positions are not finite")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise InputError(f"mesh {i}: face index out of range")
        positions.append(v)
        indices.append((f + offset).astype(np.uint32).ravel())
        offset += len(v)
    if not positions:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.uint32)
    return (np.ascontiguousarray(np.concatenate(positions)),
            np.ascontiguousarray(np.concatenate(indices)))


def _gather_values(values, n_vertices) -> np.ndarray:
    if values is None:
        return np.zeros((n_vertices, 0), np.float32)
    if (isinstance(values, (list, tuple)) and values
            and all(np.ndim(a) == 2 for a in values)):     # one per mesh
        widths = {np.shape(a)[1] for a in values}
        if len(widths) != 1:
            raise InputError(f"values_per_vertex: the meshes' arrays have "
                             f"different channel counts {sorted(widths)}")
        values = np.concatenate([np.asarray(a, np.float32) for a in values])
    values = np.asarray(values, np.float32)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != n_vertices:
        raise InputError(f"values_per_vertex: shape {values.shape} does not "
                         f"match the meshes' {n_vertices} vertices")
    if not np.all(np.isfinite(values)):
        raise InputError("values_per_vertex: values are not finite")
    return values
