"""pyrender scenes into float32 colour targets (:class:`FloatOffscreenRenderer`).

Renders a ``pyrender.Scene`` like ``pyrender.OffscreenRenderer``, but into
``GL_RGBA32F`` colour targets read back as ``GL_FLOAT`` (pyrender itself
allocates 8-bit targets); 4x multisampling as in pyrender.  pyrender's shaders
still end in ``clamp(..., 0, 1)``, so this path is for colours in [0, 1]
(shaded previews, masks) at float precision instead of 1/255.  It shares the
process's EGL context (:mod:`renderer.gl_context`, thread affinity there).  A
pyrender ``Mesh`` can be in one renderer's GL state at a time (pyrender raises
otherwise): give each renderer its own ``Mesh`` objects.  pyrender reads
integer colour lists as 0..255: write ``baseColorFactor=[1.0, 1.0, 1.0, 1.0]``,
not ``[1, 1, 1, 1]``.
"""
from __future__ import annotations

import pyrender  # noqa: E402  (PYOPENGL_PLATFORM is set by renderer/__init__)
from pyrender.constants import RenderFlags
from OpenGL import GL as gl

from .gl_context import GLOwner, _attach, _check_size, _linear_depth, _read_pixels, shared_context

_SAMPLES = 4   # multisampling (pyrender's own choice)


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
        self._bind_thread()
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
        self._check_thread()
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
            self._check_thread()
            shared_context()
            self._renderer.delete()
            self._renderer = None
