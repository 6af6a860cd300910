"""Exact float32 read-back from OpenGL: per-vertex data.

Two paths share one headless EGL context per process
(:mod:`renderer.gl_context`, which has the GL helpers both use):

* :class:`renderer.gl_pyrender.FloatOffscreenRenderer` renders a
  ``pyrender.Scene`` into float targets (importable from here too);
* :func:`render_vertex_data` (this module) rasterises arbitrary float vertex attributes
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

Thread affinity: see :mod:`renderer.gl_context`.

Frames: camera pose is a 4x4 camera-to-world matrix, OpenGL camera frame
(looks down -Z, +Y up); meshes are given in world coordinates (millimetres);
images have row 0 at the top.

Size: one rasteriser of per-vertex data and the buffers it keeps between frames; half of the module is its notes.
"""
from __future__ import annotations

import ctypes
from contextlib import contextmanager

import numpy as np

from .errors import InputError

import pyrender  # noqa: E402  (PYOPENGL_PLATFORM is set by renderer/__init__)
from OpenGL import GL as gl

# The context, its helpers and the pyrender path live in their own modules; their
# names stay importable from here.
from .gl_context import (BUFFER_HEADROOM, BUFFER_QUANTUM, GLOwner, _attach, _check_size,  # noqa: F401
                         _linear_depth, _read_pixels, _read_pixels_into, _set_draw_state, _view_projection,
                         buffer_size, compile_program, delete_framebuffer, float_framebuffer, shared_context)
from .gl_pyrender import FloatOffscreenRenderer, FloatRenderer  # noqa: F401
from .read_back import arrange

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


# ---------------------------------------------------------------------------
# arbitrary per-vertex float data, unclamped
# ---------------------------------------------------------------------------

def _data_shaders(n: int, coverage: bool, depth: bool = False) -> tuple[str, str]:
    """GLSL for a pass-through of ``n`` vec4 attributes into ``n`` targets;
    with ``coverage`` the first channel is the constant 1 instead (an
    interpolated constant is not exactly 1 under perspective), or with
    ``depth`` too the sample's window depth ``gl_FragCoord.z``."""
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
        fs += ["  o0.x = gl_FragCoord.z;" if depth else "  o0.x = 1.0;"]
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
        self._bind_thread()
        self._max_targets = min(
            8, int(gl.glGetIntegerv(gl.GL_MAX_DRAW_BUFFERS)),
            int(gl.glGetIntegerv(gl.GL_MAX_VERTEX_ATTRIBS)) - 1)
        self._programs: dict[tuple[int, bool, bool], int] = {}
        self._fbo = None     # (dims, n_targets, fb, renderbuffers)
        self._triangles = TriangleBuffers()
        self._scratches: dict[str, np.ndarray] = {}   # read-back memory kept from draw to draw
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
               cull_back_faces=False, region: tuple[int, int] | None = None,
               downsample: int = 1, window_depth: bool = False):
        """Rasterise per-vertex float data; see :func:`render_vertex_data`.

        ``cull_back_faces`` is one bool for every mesh or one per mesh (a closed
        mesh's back faces are always hidden by its front ones: culling them draws
        the same picture with half the triangles, while an open one needs both).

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
        mean is a sum of 4 floats times 1/4 (:func:`renderer.read_back.arrange`),
        so the coverage stays an exact multiple of 1/4.

        ``window_depth``: the coverage result is each drawn sample's window depth
        in (0, 1] instead of 1 (0 where nothing is drawn), for a caller that
        resolves depth itself; only with one sample a pixel and no downsampling.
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
        if window_depth and (downsample != 1 or self._samples != 1):
            raise InputError("window_depth needs one sample a pixel and no downsampling")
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

        self._check_thread()
        shared_context()
        per_pass = min(self.targets_per_pass, n_vec4)
        fb = self._framebuffer(per_pass)
        # One contiguous plane per attachment, bottom row first as GL reads, in memory this
        # renderer keeps (a fresh array would fault its pages in every frame); flipped,
        # interleaved and averaged into the results in one pass at the end.
        acc = self._scratch("planes", (n_vec4, rh, rw, 4))
        plane = self._scratch("plane", (rh, rw, 4)) if self._samples > 1 else None
        runs = _cull_runs(meshes, cull_back_faces, n_indices)
        with tb.bound(positions, indices, slots, source=meshes):
            _set_draw_state(view_w, view_h, runs[0][0])
            if (rw, rh) != (w, h):
                gl.glEnable(gl.GL_SCISSOR_TEST)
                gl.glScissor(0, y_read, rw, rh)
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fb)

            for first in range(0, n_vec4, per_pass):
                n = min(per_pass, n_vec4 - first)
                program = self._program(n, first == 0, window_depth)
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
                    for run, (cull, start, count) in enumerate(runs):
                        if run:
                            (gl.glEnable if cull else gl.glDisable)(gl.GL_CULL_FACE)
                        gl.glDrawElements(gl.GL_TRIANGLES, count, gl.GL_UNSIGNED_INT,
                                          ctypes.c_void_p(4 * start))
                    if len(runs) > 1:       # the next sample's (or pass's) first run
                        (gl.glEnable if runs[0][0] else gl.glDisable)(gl.GL_CULL_FACE)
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
        return arrange(acc, k, downsample)

    def delete(self) -> None:
        """Free this renderer's GL objects (the shared context stays)."""
        if self._deleted:
            return
        self._check_thread()
        shared_context()
        self._delete_framebuffers()
        self._triangles.delete()
        for vs_fs_program in self._programs.values():
            gl.glDeleteProgram(vs_fs_program)
        self._programs = {}
        self._deleted = True

    # -- GL object management ------------------------------------------------

    def _scratch(self, name: str, shape: tuple) -> np.ndarray:
        """A float32 array of ``shape`` in memory kept for ``name`` (grown when too small; its
        contents are whatever was left in it)."""
        size = int(np.prod(shape))
        buf = self._scratches.get(name)
        if buf is None or buf.size < size:
            buf = self._scratches[name] = np.empty(size, np.float32)
        return buf[:size].reshape(shape)

    def _program(self, n: int, coverage: bool, depth: bool = False) -> int:
        key = (n, coverage, coverage and depth)
        if key not in self._programs:
            self._programs[key] = compile_program(*_data_shaders(n, coverage, depth))
        return self._programs[key]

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


# One default renderer per thread (each thread draws in its own EGL context).
_default_data_renderers: dict[int, VertexDataRenderer] = {}


def _data_renderer(width: int, height: int,
                   samples: int) -> VertexDataRenderer:
    import threading
    tid = threading.get_ident()
    r = _default_data_renderers.get(tid)
    if r is None or r.samples != samples:
        if r is not None:
            r.delete()
        r = _default_data_renderers[tid] = VertexDataRenderer(width, height, samples)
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


def _jitter(pv, dx, dy, width, height) -> np.ndarray:
    """``pv`` with the image shifted by (-dx, -dy) px, so that the rasteriser's
    pixel-centre sample lands at centre + (dx, dy) (x right, y up)."""
    out = pv.astype(np.float64)
    out[0] -= (2.0 * dx / width) * out[3]
    out[1] -= (2.0 * dy / height) * out[3]
    return out.astype(np.float32)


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


def _mesh_list(meshes) -> list:
    if hasattr(meshes, "vertices") and hasattr(meshes, "faces"):
        return [meshes]
    return list(meshes)


def _cull_runs(meshes, cull_back_faces, n_indices: int) -> list[tuple[bool, int, int]]:
    """The draw calls of one pass: ``(cull, first index, index count)`` for each run of
    consecutive meshes with the same ``cull_back_faces`` (one bool, or one per mesh), in
    the meshes' order (the depth test then resolves ties as one draw would).  Called only
    with at least one mesh to draw."""
    if isinstance(cull_back_faces, (bool, np.bool_)):
        return [(bool(cull_back_faces), 0, n_indices)]
    flags = [bool(c) for c in cull_back_faces]
    counts = [3 * int(np.shape(m.faces)[0]) for m in _mesh_list(meshes)]
    if len(flags) != len(counts):
        raise InputError(f"cull_back_faces: {len(flags)} flags for {len(counts)} meshes")
    runs: list[tuple[bool, int, int]] = []
    first = 0
    for cull, count in zip(flags, counts):
        if runs and runs[-1][0] == cull:
            runs[-1] = (cull, runs[-1][1], runs[-1][2] + count)
        else:
            runs.append((cull, first, count))
        first += count
    return runs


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
