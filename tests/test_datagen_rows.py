"""The path tracer's fast array helpers give the same bits as the plain numpy
forms they replace (a dataset must stay reproducible by its command): each is
compared, bit for bit, with the straightforward expression.  The per-pixel
accumulator adds every value in order, as numpy's unbuffered ``add.at``."""
from __future__ import annotations

import numpy as np
import pytest

from datagen import brdf
from datagen.brdf import (
    sample_ggx_vndf,
    sample_material,
    smith_lambda,
    tangent_frames,
    to_local,
)
from datagen.rows import dot3, norm3, put_rows, take_rows
from datagen.tracer import _Acc
from renderer.sh import sh_basis, sh_basis_planar

RNG = np.random.default_rng(2024)
F32 = np.float32


def bits(a: np.ndarray) -> bytes:
    return a.dtype.str.encode() + str(a.shape).encode() + np.ascontiguousarray(a).tobytes()


def unit(m: int) -> np.ndarray:
    v = RNG.standard_normal((m, 3)).astype(F32)
    return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(F32)


def awkward_vectors(m: int) -> np.ndarray:
    """Random float32 3-vectors of wide range, with signed zeros, infinities and NaNs among them."""
    v = (RNG.standard_normal((m, 3)) * 10.0 ** RNG.uniform(-20, 20, (m, 3))).astype(F32)
    v[:64] = RNG.choice(np.array([0.0, -0.0, 1.0, -1.0], F32), (64, 3))
    v[64:72, 0] = np.inf
    v[72:76, 1] = np.nan
    return v


def test_dot3_rounds_as_einsum():
    a, b = awkward_vectors(200_000), awkward_vectors(200_000)
    with np.errstate(all="ignore"):
        assert bits(dot3(a, b)) == bits(np.einsum("ij,ij->i", a, b))
    minus_zero = np.array([[-0.0, -0.0, -0.0]], F32)
    assert bits(dot3(minus_zero, np.ones((1, 3), F32))) == bits(np.einsum("ij,ij->i", minus_zero, np.ones((1, 3), F32)))


def test_norm3_is_numpys_norm():
    a = awkward_vectors(200_000)
    with np.errstate(all="ignore"):
        assert bits(norm3(a)) == bits(np.linalg.norm(a, axis=1))


@pytest.mark.parametrize("shape", [(1000, 3), (1000, 2), (1000,), (1000, 9)])
def test_take_and_put_rows_are_fancy_indexing(shape):
    a = RNG.random(shape).astype(F32)
    idx = np.sort(RNG.choice(len(a), 300, replace=False))
    assert bits(take_rows(a, idx)) == bits(a[idx])
    values = RNG.random((300,) + shape[1:])
    expect = a.copy()
    expect[idx] = values
    put_rows(a, idx, values)
    assert bits(a) == bits(expect)
    strided = np.zeros((1000, 6), F32)[:, :3]          # not contiguous: the fallback
    put_rows(strided, idx, np.ones((300, 3)))
    assert strided.sum() == 900


def test_planar_sh_basis_is_sh_basis_transposed():
    # the tracer's per-basis layers use the planar layout; test_sh checks sh_basis itself against scipy
    d = unit(50_000)
    planar = sh_basis_planar(d)
    assert planar.flags.c_contiguous and planar.dtype == F32
    assert bits(planar) == bits(np.ascontiguousarray(sh_basis(d).T))


def _vndf_with_stacks(wo_local, alpha, u1, u2):
    """sample_ggx_vndf written with 3-vectors (np.stack, np.linalg.norm, np.cross, einsum)."""
    a = np.asarray(alpha, dtype=F32)
    vh = np.stack([a * wo_local[:, 0], a * wo_local[:, 1], wo_local[:, 2]], axis=-1)
    vh /= np.linalg.norm(vh, axis=1, keepdims=True)
    lensq = vh[:, 0] ** 2 + vh[:, 1] ** 2
    inv = np.where(lensq > 0, 1.0 / np.sqrt(np.maximum(lensq, 1e-30)), 0.0).astype(F32)
    t1 = np.stack([-vh[:, 1] * inv, vh[:, 0] * inv, np.zeros_like(inv)], axis=-1)
    t1[lensq <= 0] = (1.0, 0.0, 0.0)
    t2 = np.cross(vh, t1)
    r = np.sqrt(u1)
    phi = F32(2.0 * np.pi) * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vh[:, 2])
    p2 = (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + s * p2
    p3 = np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    nh = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    ne = np.stack([a * nh[:, 0], a * nh[:, 1], np.maximum(nh[:, 2], 0.0)], axis=-1)
    ne /= np.maximum(np.linalg.norm(ne, axis=1, keepdims=True), 1e-20)
    vdot = np.einsum("ij,ij->i", wo_local, ne)
    wi = (2.0 * vdot)[:, None] * ne - wo_local
    lam_o = smith_lambda(wo_local[:, 2], a)
    lam_i = smith_lambda(wi[:, 2], a)
    weight = (1.0 + lam_o) / (1.0 + lam_o + lam_i)
    weight = np.where(wi[:, 2] > 0, weight, 0.0).astype(F32, copy=False)
    return wi.astype(F32, copy=False), weight


def _views(m: int) -> np.ndarray:
    wo = unit(m)
    wo[:, 2] = np.maximum(np.abs(wo[:, 2]), 1e-4)
    wo[:100] = (0.0, 0.0, 1.0)          # normal incidence: the degenerate tangent
    wo[100:200, 0] = -0.0
    return wo


@pytest.mark.parametrize("alpha", ["per-row", 0.25])
def test_vndf_sampling_is_the_vector_form(alpha):
    m = 100_000
    wo = _views(m)
    a = RNG.uniform(0.02, 1.0, m).astype(F32) if alpha == "per-row" else F32(alpha)
    u = RNG.random((m, 2), dtype=F32)
    u[:50] = 0.0
    got, want = sample_ggx_vndf(wo, a, u[:, 0], u[:, 1]), _vndf_with_stacks(wo, a, u[:, 0], u[:, 1])
    assert [bits(x) for x in got] == [bits(x) for x in want]


def test_material_sampling_is_the_masked_form():
    m = 100_000
    wo = _views(m)
    albedo = RNG.random((m, 3), dtype=F32)
    alpha = RNG.uniform(0.02, 1.0, m).astype(F32)
    f0 = np.where(RNG.random(m) < 0.5, 0.04, 0.0).astype(F32)
    u = RNG.random((m, 3), dtype=F32)
    wi, w = sample_material(wo, albedo, alpha, f0, u)
    # The same with boolean masks, as it was written first.
    spec = u[:, 0] < brdf.schlick(wo[:, 2], f0)
    wi_ref = brdf.sample_cosine(u[:, 1], u[:, 2])
    w_ref = albedo.copy()
    ws, gw = _vndf_with_stacks(wo[spec], alpha[spec], u[spec, 1], u[spec, 2])
    wi_ref[spec] = ws
    w_ref[spec] = gw[:, None]
    assert bits(wi) == bits(wi_ref) and bits(w) == bits(w_ref)
    t, b = tangent_frames(wo)
    local = np.stack([np.einsum("ij,ij->i", u, t), np.einsum("ij,ij->i", u, b), np.einsum("ij,ij->i", u, wo)], -1)
    assert bits(to_local(u, t, b, wo)) == bits(local)


P, S = 500, 8       # pixels, samples per pixel in a batch


def _added_in_order(ref: np.ndarray, bins: np.ndarray, vals: np.ndarray) -> None:
    """``ref[bins[i], j] += vals[i, j]`` one value at a time, in order of i (numpy's unbuffered add.at)."""
    np.add.at(ref, (bins[:, None], np.arange(ref.shape[1])[None, :]), vals.astype(np.float64))


@pytest.mark.parametrize("k", [1, 3, 27])
def test_accumulating_by_pixel_adds_each_value_in_order(k):
    acc = _Acc(P)
    ref = np.zeros((P, k))
    for _ in range(3):
        bins = RNG.integers(0, P, 4000)
        vals = (RNG.standard_normal((4000, k)) * 10.0 ** RNG.uniform(-8, 8, (4000, k))).astype(F32)
        acc.add_planar("x", bins, np.ascontiguousarray(vals.T))
        _added_in_order(ref, bins, vals)
    assert bits(acc.get("x", k)) == bits(ref)


@pytest.mark.parametrize("k", [1, 9])
@pytest.mark.parametrize("fraction", [0.3, 1.0])
def test_accumulating_camera_samples_bins_them_by_pixel(k, fraction):
    n = S * P
    acc = _Acc(P)
    ref = np.zeros((P, k))
    dense_sum = np.zeros((P, k))
    for _ in range(3):
        rows = np.sort(RNG.choice(n, int(fraction * n), replace=False))
        vals = (RNG.standard_normal((len(rows), k)) * RNG.uniform(0.5, 2.0, (len(rows), k))).astype(F32)
        vals[:20] = -0.0
        acc.add_rows("x", n, rows, np.ascontiguousarray(vals.T) if k > 1 else vals[:, 0])
        _added_in_order(ref, rows % P, vals)       # sample j is pixel j % P
        dense = np.zeros((n, k), F32)              # every sample of the batch, 0 where there is none
        dense[rows] = vals
        dense_sum += dense.reshape(S, P, k).sum(axis=0, dtype=np.float64)
    assert bits(acc.get("x", k)) == bits(ref)
    assert np.allclose(acc.get("x", k), dense_sum, rtol=0, atol=1e-12)     # the per-pixel sums, to rounding
