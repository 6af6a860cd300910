"""Compiled (numba) kernels of the path tracer's surfaces: textures, materials, scattering.

:func:`scatter` is one surface interaction of many rays (hit point, floor or
object material with its texture, shading frame, BRDF sample, survivor
compaction); :func:`sample_material`, :func:`sample_ggx_vndf`,
:func:`floor_material` and :func:`texture_lookup` expose its parts for the
tests, which compare them with the numpy reference forms of
:mod:`datagen.brdf` and :mod:`datagen.wood`; :func:`scene_tables` turns a
scene's materials into the arrays the kernels read.  Written as
:mod:`datagen.kernels` says (inlined helpers, flat views, float64 arithmetic).
"""
from __future__ import annotations

import math

import numpy as np

from .jit_cache import njit
from .kernels import _INLINE, _JIT, FLOOR, THR_OF_ROW, THR_ONE


# ------------------------------------------------------------ textures ----
@njit(**_INLINE)
def _texture(texs, tex, x, y, z):
    """Trilinear lookup of texture ``tex`` of the tables ``texs`` at (x, y, z) in its frame: (r, g, b).

    As :meth:`datagen.wood.TextureGrid.lookup` (clamped at the grid's faces).
    ``texs`` is ``(values, first, size, lower, inv_step)``: the grid values
    of all textures, flat (3 V,) float32, each texture's grid points in C
    order from point ``first[tex]`` (T,) int64, its grid size (T, 3) int64
    (size 1 along z for a 2-D texture), lower corner and reciprocal step
    (T, 3) float64.  The values are read from the grid itself rather than
    from per-cell copies of the corners: a third of the memory.
    """
    values, first, size, lower, inv_step = texs
    n0, n1, n2 = size[tex, 0], size[tex, 1], size[tex, 2]
    g0 = (x - lower[tex, 0]) * inv_step[tex, 0]
    g1 = (y - lower[tex, 1]) * inv_step[tex, 1]
    g2 = (z - lower[tex, 2]) * inv_step[tex, 2]
    # Cell (clamped to the grid; floor = truncation once clamped at 0) and position in it.
    # Clamped before the conversion (int() of inf, NaN or 2^63 and beyond is undefined):
    # max(0.0, nan) is 0.0.
    i0 = min(int(min(max(0.0, g0), n0)), max(n0 - 2, 0))
    i1 = min(int(min(max(0.0, g1), n1)), max(n1 - 2, 0))
    i2 = min(int(min(max(0.0, g2), n2)), max(n2 - 2, 0))
    f0 = min(max(g0 - i0, 0.0), 1.0)
    f1 = min(max(g1 - i1, 0.0), 1.0)
    f2 = min(max(g2 - i2, 0.0), 1.0)
    s0 = 3 * n1 * n2 if n0 > 1 else 0
    s1 = 3 * n2 if n1 > 1 else 0
    k = 3 * (first[tex] + (i0 * n1 + i1) * n2 + i2)
    e0, e1 = 1.0 - f0, 1.0 - f1
    w00, w01, w10, w11 = e0 * e1, e0 * f1, f0 * e1, f0 * f1
    # Written out per channel: as two calls of an inlined bilinear helper (one
    # per z plane) the whole tracer ran 20 % slower.
    if n2 > 1:
        e2 = 1.0 - f2
        r = g = b = 0.0
        for c in range(3):
            v = (e2 * (w00 * values[k + c] + w01 * values[k + s1 + c] + w10 * values[k + s0 + c]
                       + w11 * values[k + s0 + s1 + c])
                 + f2 * (w00 * values[k + 3 + c] + w01 * values[k + s1 + 3 + c] + w10 * values[k + s0 + 3 + c]
                         + w11 * values[k + s0 + s1 + 3 + c]))
            if c == 0:
                r = v
            elif c == 1:
                g = v
            else:
                b = v
        return r, g, b
    r = w00 * values[k] + w01 * values[k + s1] + w10 * values[k + s0] + w11 * values[k + s0 + s1]
    g = w00 * values[k + 1] + w01 * values[k + s1 + 1] + w10 * values[k + s0 + 1] + w11 * values[k + s0 + s1 + 1]
    b = w00 * values[k + 2] + w01 * values[k + s1 + 2] + w10 * values[k + s0 + 2] + w11 * values[k + s0 + s1 + 2]
    return r, g, b


@njit(**_JIT)
def texture_lookup(texs, tex, p):
    """(M, 3) float32 albedo of texture ``tex`` at points p (M, 3) (for the tests)."""
    out = np.empty((p.shape[0], 3), dtype=np.float32)
    for i in range(p.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _texture(texs, tex, p[i, 0], p[i, 1], p[i, 2])
    return out


# ------------------------------------------------------------ material ----
@njit(**_INLINE)
def _smith_lambda(c, a):
    c2 = max(c * c, 1e-12)
    return 0.5 * (math.sqrt(1.0 + a * a * (max(1.0 - c2, 0.0) / c2)) - 1.0)


@njit(**_INLINE)
def _sample_ggx_vndf(w0, w1, w2, a, u1, cos_phi, sin_phi):
    """One GGX visible-normal sample (as :func:`datagen.brdf.sample_ggx_vndf`): wi (local) and G2/G1.

    Divisions by a length are multiplications by its reciprocal: a division
    costs as much as a square root, and this is the tracer's costliest loop.
    """
    vh0, vh1, vh2 = a * w0, a * w1, w2
    inv = 1.0 / math.sqrt(vh0 * vh0 + vh1 * vh1 + vh2 * vh2)
    vh0, vh1, vh2 = vh0 * inv, vh1 * inv, vh2 * inv
    lensq = vh0 * vh0 + vh1 * vh1
    if lensq > 0.0:
        inv = 1.0 / math.sqrt(lensq)
        t10, t11 = -vh1 * inv, vh0 * inv
    else:
        t10, t11 = 1.0, 0.0
    t20, t21, t22 = -vh2 * t11, vh2 * t10, vh0 * t11 - vh1 * t10
    r = math.sqrt(u1)
    p1 = r * cos_phi
    p2 = r * sin_phi
    s = 0.5 * (1.0 + vh2)
    p2 = (1.0 - s) * math.sqrt(max(1.0 - p1 * p1, 0.0)) + s * p2
    p3 = math.sqrt(max(1.0 - p1 * p1 - p2 * p2, 0.0))
    ne0 = a * (p1 * t10 + p2 * t20 + p3 * vh0)
    ne1 = a * (p1 * t11 + p2 * t21 + p3 * vh1)
    ne2 = max(p2 * t22 + p3 * vh2, 0.0)
    inv = 1.0 / max(math.sqrt(ne0 * ne0 + ne1 * ne1 + ne2 * ne2), 1e-20)
    ne0, ne1, ne2 = ne0 * inv, ne1 * inv, ne2 * inv
    vd2 = 2.0 * (w0 * ne0 + w1 * ne1 + w2 * ne2)
    wi0, wi1, wi2 = vd2 * ne0 - w0, vd2 * ne1 - w1, vd2 * ne2 - w2
    if wi2 > 0.0:
        lam_o = _smith_lambda(w2, a)
        weight = (1.0 + lam_o) / (1.0 + lam_o + _smith_lambda(wi2, a))
    else:
        weight = 0.0
    return wi0, wi1, wi2, weight


@njit(**_JIT)
def sample_ggx_vndf(wo, alpha, u, trig):
    """:func:`datagen.brdf.sample_ggx_vndf` compiled, for one α: wi (M, 3) and weight (M,) float32.

    ``wo`` (M, 3) float32 local view directions (z > 0); ``u`` (M, 3) float32
    uniforms, of which columns 1 and 2 are used (column 0 picks a lobe
    elsewhere), ``trig = azimuth_trig(u)``.
    """
    m = wo.shape[0]
    wi = np.empty((m, 3), dtype=np.float32)
    w = np.empty(m, dtype=np.float32)
    vf, uf, tf, of = wo.reshape(wo.size), u.reshape(u.size), trig.reshape(trig.size), wi.reshape(wi.size)
    for i in range(m):
        of[3 * i], of[3 * i + 1], of[3 * i + 2], w[i] = _sample_ggx_vndf(
            vf[3 * i], vf[3 * i + 1], vf[3 * i + 2], alpha, uf[3 * i + 1], tf[2 * i], tf[2 * i + 1])
    return wi, w


@njit(**_INLINE)
def _sample_material(w0, w1, w2, ar, ag, ab, alpha, f0, u0, u1, cos_phi, sin_phi):
    """One sample of the material (as :func:`datagen.brdf.sample_material`): wi (local) and RGB weight."""
    c = 1.0 - min(max(w2, 0.0), 1.0)
    c2 = c * c
    fr = f0 + (1.0 - f0) * (c2 * c2 * c) if f0 > 0.0 else 0.0
    if u0 < fr:
        wi0, wi1, wi2, g = _sample_ggx_vndf(w0, w1, w2, alpha, u1, cos_phi, sin_phi)
        return wi0, wi1, wi2, g, g, g
    r = math.sqrt(u1)
    return r * cos_phi, r * sin_phi, math.sqrt(max(1.0 - u1, 0.0)), ar, ag, ab


@njit(**_JIT)
def sample_material(wo, albedo, alpha, f0, u, trig):
    """:func:`datagen.brdf.sample_material` compiled: wi (M, 3) and weight (M, 3) float32.

    ``trig = azimuth_trig(u)``.
    """
    m = wo.shape[0]
    wi = np.empty((m, 3), dtype=np.float32)
    w = np.empty((m, 3), dtype=np.float32)
    for i in range(m):
        (wi[i, 0], wi[i, 1], wi[i, 2], w[i, 0], w[i, 1], w[i, 2]) = _sample_material(
            wo[i, 0], wo[i, 1], wo[i, 2], albedo[i, 0], albedo[i, 1], albedo[i, 2], alpha[i], f0[i],
            u[i, 0], u[i, 1], trig[i, 0], trig[i, 1])
    return wi, w


@njit(**_INLINE)
def _floor_material(floor, patches, texs, x, y):
    """Albedo, α and f0 of the floor at (x, y): the base material, or that of the last patch over it."""
    base_albedo, base_alpha, base_f0 = floor
    ar, ag, ab = base_albedo[0], base_albedo[1], base_albedo[2]
    alpha, f0 = base_alpha, base_f0
    centre, rot, half, p_albedo, p_alpha, p_f0, p_tex = patches
    for k in range(centre.shape[0]):
        dx, dy = x - centre[k, 0], y - centre[k, 1]
        lu = rot[k, 0] * dx + rot[k, 1] * dy
        lv = rot[k, 0] * dy - rot[k, 1] * dx
        if abs(lu) < half[k, 0] and abs(lv) < half[k, 1]:
            if p_tex[k] >= 0:
                ar, ag, ab = _texture(texs, p_tex[k], lu, lv, 0.0)
            else:
                ar, ag, ab = p_albedo[k, 0], p_albedo[k, 1], p_albedo[k, 2]
            alpha, f0 = p_alpha[k], p_f0[k]
    return ar, ag, ab, alpha, f0


@njit(**_JIT)
def floor_material(floor, patches, texs, p):
    """Albedo (M, 3), α (M,) and f0 (M,) float32 of the floor at points p (M, 3)."""
    m = p.shape[0]
    albedo = np.empty((m, 3), dtype=np.float32)
    alpha = np.empty(m, dtype=np.float32)
    f0 = np.empty(m, dtype=np.float32)
    for i in range(m):
        albedo[i, 0], albedo[i, 1], albedo[i, 2], alpha[i], f0[i] = _floor_material(floor, patches, texs,
                                                                                    p[i, 0], p[i, 1])
    return albedo, alpha, f0


# ------------------------------------------------------------- scatter ----
@njit(**_JIT)
def _floor_first(rows, kind):
    """Positions in ``rows`` of its floor hits, then of the others, each in order."""
    order = np.empty(rows.shape[0], dtype=np.int64)
    n = 0
    for floor in (True, False):
        for i in range(rows.shape[0]):
            if (kind[rows[i]] == FLOOR) == floor:
                order[n] = i
                n += 1
    return order


@njit(**_JIT)
def scatter(rows, kind, t, obj, face, uv, ng, o, o_stride, d, thr, thr_mode, u, trig, corner_normals, objects, floor,
            patches, texs, epsilon):
    """Scatter the rays ``rows`` at their surface hits (floor or object) and keep the survivors.

    Parameters
    ----------
    rows : (M,) int64, rays to scatter (indices into the hit and ray arrays).
    kind, t, obj, face, uv, ng : the hits of those arrays (:class:`datagen.geometry.Hits`).
    o, o_stride, d : the rays (see :func:`datagen.kernels.pack_rays`).
    thr, thr_mode : float32 throughputs, (M, 3) one per entry of ``rows`` (``THR_OF_ROW``),
        (N, 3) one per ray (``THR_OF_RAY``), or 1 (``THR_ONE``, thr unused): :mod:`datagen.kernels`.
    u : (M, 3) float32 uniforms and ``trig = azimuth_trig(u)``, one row per entry of ``rows``.
    corner_normals : (F, 9) float32, the vertex normals at each face's corners.
    objects : (albedo (N, 3) float32, α (N,) float32, f0 (N,) float32, texture (N,) int64 or −1).
    floor : (albedo (3,) float64, α, f0), the base floor material.
    patches : (centre (K, 2), (cos, sin) of the angle (K, 2), half size (K, 2), albedo (K, 3),
        α (K,), f0 (K,)) float32 and texture (K,) int64 (−1: plain albedo).
    texs : texture tables (see :func:`_texture`).
    epsilon : float, offset of a new origin from an object surface along its normal, mm.

    Returns
    -------
    new_o, new_d, new_thr : (n, 3) float32 of the n survivors: those on the floor, then those on
        objects, each in the order of ``rows``;
    keep : (n,) int64 positions of the survivors in ``rows``;
    alpha : (M,) float32 GGX α of the material at each hit.

    Floor hits (z = 0, normal +Z) sample the floor material in the world
    frame; a survivor leaves upwards.  Object hits use the interpolated
    vertex normal (two-sided, falling back to the geometric normal where the
    viewer is behind it) and survive when the new direction leaves the
    geometric surface with a non-zero weight; their origin is lifted by
    ``epsilon`` along the geometric normal.
    """
    m = rows.shape[0]
    new_o = np.empty((m, 3), dtype=np.float32)
    new_d = np.empty((m, 3), dtype=np.float32)
    new_thr = np.empty((m, 3), dtype=np.float32)
    keep = np.empty(m, dtype=np.int64)
    alpha_out = np.empty(m, dtype=np.float32)
    o_albedo, o_alpha, o_f0, o_tex = objects
    corners = corner_normals.reshape(corner_normals.size)
    n = 0
    # Floor hits first, then object hits (each in the order of rows), as
    # generator 1.0 kept them: the next bounce's random numbers go to the
    # survivors in this order.
    for i in _floor_first(rows, kind):
        r = rows[i]
        j = r * o_stride
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        ti = t[r]
        px, py, pz = o[j, 0] + ti * dx, o[j, 1] + ti * dy, o[j, 2] + ti * dz
        if kind[r] == FLOOR:
            ar, ag, ab, alpha, f0 = _floor_material(floor, patches, texs, px, py)
            alpha_out[i] = alpha
            wo2 = max(-dz, 1e-4)
            wi0, wi1, wi2, w0, w1, w2 = _sample_material(-dx, -dy, wo2, ar, ag, ab, alpha, f0,
                                                         u[i, 0], u[i, 1], trig[i, 0], trig[i, 1])
            if not wi2 > 0.0:
                continue
            new_o[n, 0], new_o[n, 1], new_o[n, 2] = px, py, 0.0
            new_d[n, 0], new_d[n, 1], new_d[n, 2] = wi0, wi1, wi2
        else:
            k = obj[r]
            alpha, f0 = o_alpha[k], o_f0[k]
            alpha_out[i] = alpha
            if o_tex[k] >= 0:
                ar, ag, ab = _texture(texs, o_tex[k], px, py, pz)
            else:
                ar, ag, ab = o_albedo[k, 0], o_albedo[k, 1], o_albedo[k, 2]
            f = 9 * face[r]
            bu, bv = uv[r, 0], uv[r, 1]
            bw = 1.0 - bu - bv
            nx = bw * corners[f] + bu * corners[f + 3] + bv * corners[f + 6]
            ny = bw * corners[f + 1] + bu * corners[f + 4] + bv * corners[f + 7]
            nz = bw * corners[f + 2] + bu * corners[f + 5] + bv * corners[f + 8]
            gx, gy, gz = ng[r, 0], ng[r, 1], ng[r, 2]
            length = math.sqrt(nx * nx + ny * ny + nz * nz)
            if length > 1e-6:
                nx, ny, nz = nx / length, ny / length, nz / length
            else:
                nx, ny, nz = gx, gy, gz
            wox, woy, woz = -dx, -dy, -dz
            if gx * wox + gy * woy + gz * woz < 0.0:
                gx, gy, gz, nx, ny, nz = -gx, -gy, -gz, -nx, -ny, -nz
            if nx * wox + ny * woy + nz * woz <= 1e-4:
                nx, ny, nz = gx, gy, gz
            # Tangent frame of Duff et al. (2017), as datagen.brdf.tangent_frames.
            sign = 1.0 if nz >= 0.0 else -1.0
            aa = -1.0 / (sign + nz)
            bb = nx * ny * aa
            tx, ty, tz = 1.0 + sign * nx * nx * aa, sign * bb, -sign * nx
            sx, sy, sz = bb, sign + ny * ny * aa, -ny
            l0 = wox * tx + woy * ty + woz * tz
            l1 = wox * sx + woy * sy + woz * sz
            l2 = max(wox * nx + woy * ny + woz * nz, 1e-4)
            wl0, wl1, wl2, w0, w1, w2 = _sample_material(l0, l1, l2, ar, ag, ab, alpha, f0,
                                                         u[i, 0], u[i, 1], trig[i, 0], trig[i, 1])
            wi0 = wl0 * tx + wl1 * sx + wl2 * nx
            wi1 = wl0 * ty + wl1 * sy + wl2 * ny
            wi2 = wl0 * tz + wl1 * sz + wl2 * nz
            if not (gx * wi0 + gy * wi1 + gz * wi2 > 0.0 and max(w0, max(w1, w2)) > 0.0):
                continue
            new_o[n, 0] = px + epsilon * gx
            new_o[n, 1] = py + epsilon * gy
            new_o[n, 2] = pz + epsilon * gz
            new_d[n, 0], new_d[n, 1], new_d[n, 2] = wi0, wi1, wi2
        if thr_mode == THR_ONE:
            new_thr[n, 0], new_thr[n, 1], new_thr[n, 2] = w0, w1, w2
        else:
            tj = i if thr_mode == THR_OF_ROW else r
            new_thr[n, 0] = thr[tj, 0] * w0
            new_thr[n, 1] = thr[tj, 1] * w1
            new_thr[n, 2] = thr[tj, 2] * w2
        keep[n] = i
        n += 1
    return new_o[:n], new_d[:n], new_thr[:n], keep[:n], alpha_out


# -------------------------------------------------------------- tables ----
def scene_tables(objects, floor) -> tuple:
    """The materials and textures of a scene as the arrays :func:`scatter` reads.

    Parameters
    ----------
    objects : list of datagen.scene.SceneObject.
    floor : datagen.scene.Floor or None.

    Returns
    -------
    (objects, floor, patches, texs) tables, see :func:`scatter` and :func:`_texture`.
    """
    grids = []

    def tex_index(material) -> int:
        if material.texture is None:
            return -1
        grids.append(material.texture)
        return len(grids) - 1

    f32 = np.float32
    obj_tex = np.array([tex_index(o.material) for o in objects], dtype=np.int64)
    obj_table = (np.array([o.material.albedo for o in objects], dtype=f32).reshape(-1, 3),
                 np.array([o.material.alpha for o in objects], dtype=f32),
                 np.array([o.material.f0 for o in objects], dtype=f32), obj_tex)
    base = floor.material if floor is not None else None
    floor_table = (np.asarray(base.albedo if base else (0.0, 0.0, 0.0), dtype=np.float64),
                   float(base.alpha) if base else 1.0, float(base.f0) if base else 0.0)
    patches = floor.patches if floor is not None else []
    patch_tex = np.array([tex_index(p.material) for p in patches], dtype=np.int64)
    patch_table = (np.array([p.centre for p in patches], dtype=f32).reshape(-1, 2),
                   np.array([(math.cos(p.angle), math.sin(p.angle)) for p in patches], dtype=f32).reshape(-1, 2),
                   np.array([p.half_size for p in patches], dtype=f32).reshape(-1, 2),
                   np.array([p.material.albedo for p in patches], dtype=f32).reshape(-1, 3),
                   np.array([p.material.alpha for p in patches], dtype=f32),
                   np.array([p.material.f0 for p in patches], dtype=f32), patch_tex)
    return obj_table, floor_table, patch_table, texture_tables(grids)


def texture_tables(grids) -> tuple:
    """Tables of :func:`_texture` for a list of :class:`datagen.wood.TextureGrid`."""
    values, first, size, lower, step = [], [], [], [], []
    start = 0
    for g in grids:
        v = np.asarray(g.values, dtype=np.float32)
        values.append(v.reshape(-1, 3))
        first.append(start)
        start += len(values[-1])
        size.append(v.shape[:3])
        lower.append(g.lower)
        step.append(g.step)
    if not grids:
        values = [np.zeros((1, 3), dtype=np.float32)]
    return (np.ascontiguousarray(np.concatenate(values)).reshape(-1), np.array(first, dtype=np.int64),
            np.array(size, dtype=np.int64).reshape(-1, 3), np.array(lower, dtype=np.float64).reshape(-1, 3),
            1.0 / np.array(step, dtype=np.float64).reshape(-1, 3))
