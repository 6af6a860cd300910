"""The diffuse-shadow layers of a frame looked up on the rasteriser (paper Eq. 11, 14).

:meth:`renderer.realtime.LayerRenderer.render` needs, per network pixel on
the floor, the shadow-field numerators ``N_obj`` (9) at the pixel's floor
point in the object frame (:meth:`renderer.prt.ShadowField.sample`), turned
into the world basis and weighted by the lighting.  In numpy that is a
hierarchical bilinear lookup of ~10,000 points, 2.5-3 ms a frame on the
project's 2-core CPU.  Here the floor square that the field covers is drawn
as one quad through the object-frame camera, and a fragment shader does the
lookup at each pixel centre with the same arithmetic as numpy's
(:func:`renderer.prt_field._lerp`: the finest level whose node rectangle holds the
point, ``texelFetch`` of the 4 nodes, the same lerp order; the coarse grid
padded with one ring of zero nodes and zero beyond it), then
``n_world = Mᵀ N_obj`` and the three outputs of a frame:

* ``shadow_inputs = n_world ∘ c / (Σ c·d)`` (9, Eq. 14's input),
* ``raw_shadow = n_world · c / (Σ c·d)`` (Eq. 11),
* ``sdiffn = n_world · c``.

Everything is float32 on the GPU (numpy: float64 coordinates, float32
tables and lerp): the floor point reaches the shader through the
rasteriser's perspective-correct interpolation, so the two paths agree to
about 1e-5 of the field's range, not bit for bit (tests/test_gl_shadow.py
holds them to 2e-4).  The per-basis export path keeps numpy's lookup.

GL: the shared EGL context of :mod:`renderer.gl_float` (use on its thread);
the field's node tables live in three ``GL_RGBA32F`` textures (channels
0-3, 4-7, 8), all levels side by side, uploaded once per field.
"""
from __future__ import annotations

import ctypes
from collections import OrderedDict

import numpy as np

from .gl_float import (GLOwner, _read_pixels_into, _view_projection, TriangleBuffers, buffer_size,
                       compile_program, delete_framebuffer, float_framebuffer, shared_context)
from .prt import ShadowField
from .sh import SH_COUNT

import pyrender  # noqa: E402  (PYOPENGL_PLATFORM is set by renderer/__init__)
from OpenGL import GL as gl

#: Levels the shader handles (the coarse grid included); finer ones fall back to numpy.
MAX_LEVELS = 8
#: Floor fields kept uploaded at once (a scene's objects), least recently used dropped.
RESIDENT_FIELDS = 16

_VERTEX = """#version 330 core
layout(location = 0) in vec3 position;
uniform mat4 PV;
out vec2 p;
void main() {
  gl_Position = PV * vec4(position, 1.0);
  p = position.xy;
}
"""

_FRAGMENT = """#version 330 core
in vec2 p;
uniform sampler2D tex0, tex1, tex2;
uniform int n_levels;                   // levels in use, the coarse grid (0) included
uniform vec2 origin[MAXL];              // node [0, 0] of each level, mm (coarse: unpadded)
uniform float cell[MAXL];               // node spacing, mm
uniform ivec2 size[MAXL];               // nodes (x, y) of each table (coarse: padded)
uniform int xoff[MAXL];                 // column of the table in the atlas
uniform vec4 box[MAXL];                 // node rectangle (lo.x, lo.y, hi.x, hi.y) of levels 1..
uniform float M[81];                    // n_world[k] = sum_i N_obj[i] M[9 i + k]
uniform float cs[9];                    // c / (sum c d)
uniform float c[9];
layout(location = 0) out vec4 o0;
layout(location = 1) out vec4 o1;
layout(location = 2) out vec4 o2;

void fetch(ivec2 at, out float v[9]) {
  vec4 a = texelFetch(tex0, at, 0), b = texelFetch(tex1, at, 0), d = texelFetch(tex2, at, 0);
  v[0] = a.x; v[1] = a.y; v[2] = a.z; v[3] = a.w; v[4] = b.x; v[5] = b.y; v[6] = b.z; v[7] = b.w; v[8] = d.x;
}

void main() {
  int lev = 0;
  for (int l = n_levels - 1; l >= 1; --l) {
    if (p.x >= box[l].x && p.x <= box[l].z && p.y >= box[l].y && p.y <= box[l].w) { lev = l; break; }
  }
  float fx, fy;
  float hx = float(size[lev].x - 1), hy = float(size[lev].y - 1);
  if (lev == 0) {
    fx = (p.x - origin[0].x) / cell[0] + 1.0;
    fy = (p.y - origin[0].y) / cell[0] + 1.0;
    if (fx < 0.0 || fx > hx || fy < 0.0 || fy > hy) { o0 = vec4(0.0); o1 = vec4(0.0); o2 = vec4(0.0); return; }
  } else {
    fx = clamp((p.x - origin[lev].x) / cell[lev], 0.0, hx);
    fy = clamp((p.y - origin[lev].y) / cell[lev], 0.0, hy);
  }
  int x0 = min(int(fx), size[lev].x - 2), y0 = min(int(fy), size[lev].y - 2);
  float ax = fx - float(x0), ay = fy - float(y0);
  ivec2 at = ivec2(xoff[lev] + x0, y0);
  float c00[9], c01[9], c10[9], c11[9], n[9];
  fetch(at, c00); fetch(at + ivec2(1, 0), c01); fetch(at + ivec2(0, 1), c10); fetch(at + ivec2(1, 1), c11);
  for (int i = 0; i < 9; ++i) {
    float top = c00[i] + (c01[i] - c00[i]) * ax;
    float bottom = c10[i] + (c11[i] - c10[i]) * ax;
    n[i] = top + (bottom - top) * ay;
  }
  float si[9];
  float raw = 0.0, num = 0.0;
  for (int k = 0; k < 9; ++k) {
    float w = 0.0;
    for (int i = 0; i < 9; ++i) w += n[i] * M[9 * i + k];
    si[k] = w * cs[k];
    raw += w * cs[k];
    num += w * c[k];
  }
  o0 = vec4(si[0], si[1], si[2], si[3]);
  o1 = vec4(si[4], si[5], si[6], si[7]);
  o2 = vec4(si[8], raw, num, 0.0);
}
""".replace("MAXL", str(MAX_LEVELS))


def _tables(field: ShadowField) -> list[tuple[np.ndarray, np.ndarray, float, tuple | None]]:
    """(table (Ly, Lx, 9), origin, cell, node rectangle or None) of the coarse grid (padded) and each level."""
    gy, gx = field.shape
    padded = np.zeros((gy + 2, gx + 2, SH_COUNT), np.float32)
    padded[1:-1, 1:-1] = field.coeffs
    out = [(padded, field.origin_xy, field.cell_mm, None)]
    for level in field.levels:
        ly, lx = level.coeffs.shape[:2]
        hi = level.origin_xy + level.cell_mm * np.array([lx - 1, ly - 1])
        out.append((level.coeffs, level.origin_xy, level.cell_mm, (*level.origin_xy, *hi)))
    return out


class ShadowFieldRenderer(GLOwner):
    """Looks up a :class:`~renderer.prt.ShadowField` for every floor pixel of a frame (see module doc).

    Use as a context manager or call :meth:`delete` to free the GL objects.
    """

    def __init__(self):
        shared_context()
        self._bind_thread()
        self._program = None
        self._fbo = None          # ((w, h), fb, renderbuffers)
        # Uploaded fields, most recent last: id(field) -> (field, textures, uniforms).  Several
        # objects' fields stay resident, so a scene does not upload every field every frame.
        self._fields: OrderedDict = OrderedDict()
        self._triangles = TriangleBuffers()
        self._deleted = False

    @staticmethod
    def supports(field: ShadowField) -> bool:
        """Whether the shader can look this field up (at most :data:`MAX_LEVELS` grids)."""
        return 1 + len(field.levels) <= MAX_LEVELS

    def render(self, field: ShadowField, square_obj: np.ndarray, pose: np.ndarray, intrinsics, rect,
               m_rot: np.ndarray, c: np.ndarray, den: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The shadow layers of the network-grid rectangle ``rect``.

        Parameters
        ----------
        field : ShadowField
            The object's field (object frame); :meth:`supports` must hold.
        square_obj : (4, 3) float
            Corners of the floor square to draw (object frame, mm, z = 0), in
            the order ``(lo, lo), (lo, hi), (hi, lo), (hi, hi)`` of x, y.
        pose : (4, 4) float
            Object-frame camera pose (camera-to-object, OpenGL frame).
        intrinsics : (fx, fy, cx, cy)
            Of the network grid, px.
        rect : (x0, y0, x1, y1) ints
            The network-grid pixels to fill (where the square projects).
        m_rot : (9, 9) float
            ``c_obj = M c``'s matrix transposed as in :meth:`LayerRenderer._shadow_numerator`:
            world numerators are ``N_obj @ m_rot``.
        c : (9,) float
            World lighting.
        den : float
            ``Σ c·d`` (> 0).

        Returns
        -------
        shadow_inputs : (rh, rw, 9) float32
        raw_shadow : (rh, rw) float32
        sdiffn : (rh, rw) float32
            Row 0 at the top of ``rect``; 0 off the floor and beyond the field.
        """
        return self.render_sum([(field, square_obj, pose, m_rot)], intrinsics, rect, c, den)

    def render_sum(self, items, intrinsics, rect, c: np.ndarray, den: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sum of several objects' shadow layers (:meth:`render`) in one pass.

        Parameters
        ----------
        items : sequence of (field, square_obj, pose, m_rot)
            Per object, :meth:`render`'s arguments of that name.
        intrinsics, rect, c, den
            As in :meth:`render`; ``rect`` holds every object's square.

        Returns
        -------
        As :meth:`render`: the layers summed over the objects.  The squares are drawn in
        turn with additive blending into one set of attachments (the outputs are linear
        in the numerators), read back once: float32 sums in the objects' order, as the
        numpy sum of the objects' layers.
        """
        if self._deleted:
            raise RuntimeError("ShadowFieldRenderer used after delete()")
        self._check_thread()
        shared_context()
        x0, y0, x1, y1 = rect
        rw, rh = x1 - x0, y1 - y0
        fb = self._framebuffer(rw, rh)
        fx, fy, cx, cy = intrinsics
        cam = pyrender.IntrinsicsCamera(fx, fy, cx - x0, cy - y0, znear=1.0, zfar=1e7)
        program = self._use_program()
        loc = gl.glGetUniformLocation
        gl.glUniform1fv(loc(program, "cs"), 9, (np.asarray(c, np.float64) / den).astype(np.float32))
        gl.glUniform1fv(loc(program, "c"), 9, np.asarray(c, np.float32))
        quads = np.concatenate([np.asarray(square, np.float32).reshape(4, 3) for _, square, _, _ in items])
        indices = np.concatenate([np.array([0, 2, 3, 0, 3, 1]) + 4 * k for k in range(len(items))]).astype(np.uint32)
        planes = np.empty((3, rh, rw, 4), np.float32)
        with self._triangles.bound(quads, indices):
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fb)
            gl.glViewport(0, 0, rw, rh)
            gl.glDisable(gl.GL_DEPTH_TEST)
            gl.glDisable(gl.GL_CULL_FACE)
            gl.glDisable(gl.GL_MULTISAMPLE)
            gl.glEnable(gl.GL_SCISSOR_TEST)
            gl.glScissor(0, 0, rw, rh)
            gl.glDrawBuffers(3, [gl.GL_COLOR_ATTACHMENT0 + i for i in range(3)])
            gl.glClearColor(0.0, 0.0, 0.0, 0.0)
            gl.glClear(gl.GL_COLOR_BUFFER_BIT)
            if len(items) > 1:      # dst + src: the clear's 0 plus each object's layers in turn
                gl.glEnable(gl.GL_BLEND)
                gl.glBlendEquation(gl.GL_FUNC_ADD)
                gl.glBlendFunc(gl.GL_ONE, gl.GL_ONE)
            else:
                gl.glDisable(gl.GL_BLEND)
            try:
                for k, (field, _, pose, m_rot) in enumerate(items):
                    self._bind_field(field, program)
                    gl.glUniformMatrix4fv(loc(program, "PV"), 1, gl.GL_TRUE,
                                          _view_projection(pose, cam, rw, rh))  # the rectangle's, whatever the buffer's
                    gl.glUniform1fv(loc(program, "M"), 81, np.ascontiguousarray(m_rot, np.float32).reshape(-1))
                    gl.glDrawElements(gl.GL_TRIANGLES, 6, gl.GL_UNSIGNED_INT, ctypes.c_void_p(24 * k))
            finally:
                gl.glDisable(gl.GL_BLEND)
            for i in range(3):
                gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0 + i)
                _read_pixels_into(planes[i], gl.GL_RGBA)
        up = planes[:, ::-1]
        shadow_inputs = np.concatenate([up[0], up[1], up[2][..., :1]], axis=-1)
        return shadow_inputs, np.ascontiguousarray(up[2][..., 1]), np.ascontiguousarray(up[2][..., 2])

    def delete(self) -> None:
        """Free the GL objects (the shared context stays)."""
        if self._deleted:
            return
        self._check_thread()
        shared_context()
        self._release_field()
        self._triangles.delete()
        if self._fbo is not None:
            delete_framebuffer(*self._fbo[1:])
            self._fbo = None
        if self._program is not None:
            gl.glDeleteProgram(self._program)
            self._program = None
        self._deleted = True

    # ------------------------------------------------------------- helpers
    def _use_program(self) -> int:
        if self._program is None:
            self._program = compile_program(_VERTEX, _FRAGMENT)
        gl.glUseProgram(self._program)
        return self._program

    def _framebuffer(self, rw: int, rh: int):
        current = self._fbo[0] if self._fbo is not None else (0, 0)
        size = buffer_size(rw, rh, current)
        if self._fbo is None or size != current:
            if self._fbo is not None:
                delete_framebuffer(*self._fbo[1:])
            self._fbo = (size, *float_framebuffer(*size, 3, depth=False))
        return self._fbo[1]

    def _bind_field(self, field: ShadowField, program: int) -> None:
        entry = self._fields.get(id(field))
        if entry is not None and entry[0] is field:
            self._fields.move_to_end(id(field))
        else:
            if entry is not None:           # a dead field's id reused
                gl.glDeleteTextures(self._fields.pop(id(field))[1])
            while len(self._fields) >= RESIDENT_FIELDS:
                gl.glDeleteTextures(self._fields.popitem(last=False)[1][1])
            tables = _tables(field)
            width = sum(t[0].shape[1] for t in tables)
            height = max(t[0].shape[0] for t in tables)
            atlas = np.zeros((height, width, 12), np.float32)
            xoff, x = [], 0
            for table, *_ in tables:
                ly, lx = table.shape[:2]
                atlas[:ly, x:x + lx, :SH_COUNT] = table
                xoff.append(x)
                x += lx
            textures = [int(t) for t in np.atleast_1d(gl.glGenTextures(3))]
            for i, tex in enumerate(textures):
                gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
                gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_NEAREST)
                gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_NEAREST)
                gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
                gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, gl.GL_RGBA32F, width, height, 0, gl.GL_RGBA, gl.GL_FLOAT,
                                np.ascontiguousarray(atlas[..., 4 * i:4 * i + 4]))
            n = len(tables)
            uniforms = {
                "origin": np.array([t[1] for t in tables], np.float32).reshape(-1),
                "cell": np.array([t[2] for t in tables], np.float32),
                "size": np.array([[t[0].shape[1], t[0].shape[0]] for t in tables], np.int32).reshape(-1),
                "xoff": np.array(xoff, np.int32),
                "box": np.array([t[3] if t[3] is not None else (0.0, 0.0, -1.0, -1.0) for t in tables],
                                np.float32).reshape(-1),
                "n": n,
            }
            entry = self._fields[id(field)] = (field, textures, uniforms)
        _, textures, u = entry
        loc = gl.glGetUniformLocation
        for i, tex in enumerate(textures):
            gl.glActiveTexture(gl.GL_TEXTURE0 + i)
            gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
            gl.glUniform1i(loc(program, f"tex{i}"), i)
        gl.glActiveTexture(gl.GL_TEXTURE0)
        n = u["n"]
        gl.glUniform1i(loc(program, "n_levels"), n)
        gl.glUniform2fv(loc(program, "origin"), n, u["origin"])
        gl.glUniform1fv(loc(program, "cell"), n, u["cell"])
        gl.glUniform2iv(loc(program, "size"), n, u["size"])
        gl.glUniform1iv(loc(program, "xoff"), n, u["xoff"])
        gl.glUniform4fv(loc(program, "box"), n, u["box"])

    def _release_field(self) -> None:
        while self._fields:
            gl.glDeleteTextures(self._fields.popitem()[1][1])
