"""The materials of the training scenes: GGX + Lambertian mixed by Fresnel.

All vectors are world-frame unit vectors (Z up) as (M, 3) float32 arrays, one
row per ray; ``wo`` points away from the surface towards the viewer (the
reverse of the incoming ray), ``wi`` away from the surface towards the light.

The material (paper 3.5: "a GGX BRDF combined with a Lambertian BRDF using a
Fresnel term") is, for albedo ρ (RGB), GGX roughness α (the α of the GGX
distribution, not its square root) and normal-incidence reflectance f0::

    f(wi, wo) = F(n·wo) · f_GGX(wi, wo) + (1 − F(n·wo)) · ρ / π
    F(c)      = f0 + (1 − f0)(1 − c)^5                     (Schlick)
    f_GGX     = D(h) G2(wi, wo) / (4 |n·wi| |n·wo|)        (white, no Fresnel inside)

D is the GGX (Trowbridge-Reitz) distribution, G2 the height-correlated Smith
masking-shadowing term.  ``f0 = 0`` switches the specular lobe off (a pure
Lambertian surface, as the white-furnace check needs).  Because the two lobe
weights F and 1 − F sum to one and neither lobe reflects more than it
receives (single-scattering GGX loses energy at high roughness, never gains),
the material never reflects more than 1 (checked in the tests).  Weighting
the lobes by F(n·wo) rather than by F(h·wo) inside the integral is the usual
"Fresnel-weighted choice" simplification: it is what makes the lobe choice an
exact importance-sampling decision.

Sampling (:func:`sample_material`): the lobe is chosen with probability
F(n·wo); the specular lobe samples the GGX distribution of visible normals
(Heitz 2018), whose throughput weight is ``G2/G1(wo)`` ≤ 1; the diffuse lobe
samples the cosine-weighted hemisphere, weight ρ.  Directions that end below
the geometric surface get weight 0 (the path ends there).
"""
from __future__ import annotations

import numpy as np

from .rows import dot3, put_rows, take_rows

#: Normal-incidence reflectance of the dielectric objects and floors (IOR 1.5).
DIELECTRIC_F0 = 0.04
#: Smallest GGX α the sampler is used with (below it a material is a mirror).
MIN_ALPHA = 0.02

_F32 = np.float32


def tangent_frames(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangents (t, b) with (t, b, n) right-handed, for unit normals n.

    Branchless construction of Duff et al. (2017).

    Parameters
    ----------
    n : (M, 3) float32 unit normals.

    Returns
    -------
    t, b : (M, 3) float32 each.
    """
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    sign = np.where(z >= 0, _F32(1.0), _F32(-1.0))
    a = _F32(-1.0) / (sign + z)
    bb = x * y * a
    t = np.stack([1.0 + sign * x * x * a, sign * bb, -sign * x], axis=-1).astype(_F32, copy=False)
    b = np.stack([bb, sign + y * y * a, -y], axis=-1).astype(_F32, copy=False)
    return t, b


def to_local(v: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Components of world vectors v (M, 3) in the frames (t, b, n): (M, 3)."""
    x = dot3(v, t)
    out = np.empty((len(x), 3), dtype=x.dtype)
    out[:, 0] = x
    out[:, 1] = dot3(v, b)
    out[:, 2] = dot3(v, n)
    return out


def to_world(v: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """World vectors of local components v (M, 3) in the frames (t, b, n): (M, 3)."""
    return v[:, 0:1] * t + v[:, 1:2] * b + v[:, 2:3] * n


def schlick(cos_theta: np.ndarray, f0) -> np.ndarray:
    """Schlick's Fresnel ``f0 + (1 − f0)(1 − cosθ)^5``; 0 where ``f0 == 0``.

    Parameters
    ----------
    cos_theta : (M,) float, cosine between the normal and the view direction.
    f0 : float or (M,) float, reflectance at normal incidence.
    """
    c = np.clip(cos_theta, 0.0, 1.0)
    m = (1.0 - c) ** 5
    f0 = np.asarray(f0, dtype=cos_theta.dtype)
    return np.where(f0 > 0, f0 + (1.0 - f0) * m, 0.0).astype(cos_theta.dtype, copy=False)


def ggx_d(cos_h: np.ndarray, alpha) -> np.ndarray:
    """GGX normal distribution ``D = α² / (π ((n·h)²(α² − 1) + 1)²)`` (1/sr)."""
    a2 = np.asarray(alpha) ** 2
    den = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (np.pi * den * den)


def smith_lambda(cos_theta: np.ndarray, alpha) -> np.ndarray:
    """Smith's Λ for GGX: ``(−1 + sqrt(1 + α² tan²θ)) / 2``."""
    c2 = np.maximum(cos_theta * cos_theta, 1e-12)
    tan2 = np.maximum(1.0 - c2, 0.0) / c2
    return 0.5 * (np.sqrt(1.0 + np.asarray(alpha) ** 2 * tan2) - 1.0)


def ggx_brdf(wi_local: np.ndarray, wo_local: np.ndarray, alpha) -> np.ndarray:
    """White GGX lobe ``D G2 / (4 cos_i cos_o)`` (1/sr), 0 below the surface.

    Parameters
    ----------
    wi_local, wo_local : (M, 3) float
        Unit directions in the local frame (normal = +z).
    alpha : float or (M,) float, GGX α.
    """
    ci, co = wi_local[:, 2], wo_local[:, 2]
    h = wi_local + wo_local
    h = h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
    g2 = 1.0 / (1.0 + smith_lambda(ci, alpha) + smith_lambda(co, alpha))
    val = ggx_d(h[:, 2], alpha) * g2 / np.maximum(4.0 * ci * co, 1e-12)
    return np.where((ci > 0) & (co > 0), val, 0.0)


def material_brdf(wi_local, wo_local, albedo, alpha, f0) -> np.ndarray:
    """The full material ``F(n·wo) f_GGX + (1 − F(n·wo)) ρ/π`` (1/sr).

    Parameters
    ----------
    wi_local, wo_local : (M, 3) float, local frame (normal = +z).
    albedo : (M, 3) or (3,) float, diffuse albedo ρ.
    alpha, f0 : float or (M,) float.

    Returns
    -------
    (M, 3) float, 0 where either direction is below the surface.
    """
    co = wo_local[:, 2]
    fr = schlick(co, f0)[:, None]
    spec = ggx_brdf(wi_local, wo_local, alpha)[:, None]
    above = ((wi_local[:, 2] > 0) & (co > 0))[:, None]
    return np.where(above, fr * spec + (1.0 - fr) * np.asarray(albedo) / np.pi, 0.0)


def sample_cosine(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Cosine-weighted hemisphere directions (pdf cosθ/π), local frame: (M, 3) float32."""
    r = np.sqrt(u1)
    phi = _F32(2.0 * np.pi) * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1.0 - u1, 0.0))],
                    axis=-1).astype(_F32, copy=False)


def sample_ggx_vndf(wo_local: np.ndarray, alpha, u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample the GGX lobe through its distribution of visible normals.

    Heitz, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4), 2018.
    The returned weight is ``f_GGX cos_i / pdf = G2(wi, wo) / G1(wo)``.

    Parameters
    ----------
    wo_local : (M, 3) float32, view directions in the local frame, z > 0.
    alpha : float or (M,) float32, GGX α.
    u1, u2 : (M,) float32 uniforms in [0, 1).

    Returns
    -------
    wi_local : (M, 3) float32 reflected directions (may point below, z ≤ 0).
    weight : (M,) float32, 0 where wi is below the surface.
    """
    a = np.asarray(alpha, dtype=_F32)
    # Component by component (1-D columns, no stacking); the arithmetic is the
    # 3-vector form's, operation for operation (stack, norm, cross).
    w0, w1, w2 = wo_local[:, 0], wo_local[:, 1], wo_local[:, 2]
    vh0, vh1, vh2 = a * w0, a * w1, w2
    length = _norm(vh0, vh1, vh2)
    vh0, vh1, vh2 = vh0 / length, vh1 / length, vh2 / length
    lensq = vh0 ** 2 + vh1 ** 2
    inv = np.where(lensq > 0, 1.0 / np.sqrt(np.maximum(lensq, 1e-30)), 0.0).astype(_F32)
    flat = lensq <= 0
    t10, t11 = -vh1 * inv, vh0 * inv
    t12 = np.zeros_like(t10)
    if flat.any():
        t10[flat], t11[flat], t12[flat] = 1.0, 0.0, 0.0
    t20, t21, t22 = vh1 * t12 - vh2 * t11, vh2 * t10 - vh0 * t12, vh0 * t11 - vh1 * t10
    r = np.sqrt(u1)
    phi = _F32(2.0 * np.pi) * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vh2)
    p2 = (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + s * p2
    p3 = np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    nh0 = p1 * t10 + p2 * t20 + p3 * vh0
    nh1 = p1 * t11 + p2 * t21 + p3 * vh1
    nh2 = p1 * t12 + p2 * t22 + p3 * vh2
    ne0, ne1 = a * nh0, a * nh1
    ne2 = np.maximum(nh2, 0.0)
    length = np.maximum(_norm(ne0, ne1, ne2), 1e-20)
    ne0, ne1, ne2 = ne0 / length, ne1 / length, ne2 / length
    vdot = w0 * ne0
    vdot += w1 * ne1
    vdot += w2 * ne2
    vdot += 0.0   # as einsum's sum from 0 (see datagen.rows.dot3)
    vd2 = 2.0 * vdot
    wi = np.empty((len(vdot), 3), dtype=np.result_type(vd2, ne0, wo_local))
    wi[:, 0] = vd2 * ne0 - w0
    wi[:, 1] = vd2 * ne1 - w1
    wi[:, 2] = vd2 * ne2 - w2
    lam_o = smith_lambda(w2, a)
    lam_i = smith_lambda(wi[:, 2], a)
    weight = (1.0 + lam_o) / (1.0 + lam_o + lam_i)
    weight = np.where(wi[:, 2] > 0, weight, 0.0).astype(_F32, copy=False)
    return wi.astype(_F32, copy=False), weight


def _norm(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Length of the vectors with components x, y, z (1-D), as ``np.linalg.norm`` of their stack."""
    s = x * x
    s += y * y
    s += z * z
    return np.sqrt(s, out=s)


def sample_material(wo_local: np.ndarray, albedo: np.ndarray, alpha: np.ndarray, f0: np.ndarray,
                    u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Importance-sample the material and return direction and throughput weight.

    With probability ``F(n·wo)`` the GGX lobe is sampled (weight G2/G1,
    colourless), otherwise the cosine lobe (weight ρ): the weight is
    ``f cosθ_i / pdf`` of the mixture's one-sample estimator.

    Parameters
    ----------
    wo_local : (M, 3) float32, view direction in the local frame (z > 0).
    albedo : (M, 3) float32, diffuse albedo.
    alpha : (M,) float32, GGX α (≥ :data:`MIN_ALPHA`).
    f0 : (M,) float32, normal-incidence reflectance (0: Lambertian only).
    u : (M, 3) float32 uniforms: u[:, 0] picks the lobe, u[:, 1:] the direction.

    Returns
    -------
    wi_local : (M, 3) float32.
    weight : (M, 3) float32, 0 where wi is below the surface.
    """
    fr = schlick(wo_local[:, 2], f0)
    spec = np.flatnonzero(u[:, 0] < fr)
    wi = sample_cosine(u[:, 1], u[:, 2])
    weight = albedo.astype(_F32, copy=True)
    if len(spec):
        us = take_rows(u, spec)
        ws, gw = sample_ggx_vndf(take_rows(wo_local, spec), np.asarray(alpha).take(spec), us[:, 1], us[:, 2])
        put_rows(wi, spec, ws)
        put_rows(weight, spec, np.repeat(gw[:, None], 3, axis=1))
    return wi, weight
