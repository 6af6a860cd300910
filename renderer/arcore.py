"""ARCore's Environmental HDR lighting in this project's SH convention (SPEC section 1).

What ARCore documents (``arcore_c_api.h``, ARCore SDK for Android):

* ``ArLightEstimate_getEnvironmentalHdrAmbientSphericalHarmonics`` gives 27
  floats, "9 sets of per-channel coefficients ... stored in a channel-major
  fashion e.g. [r0, g0, b0, r1, g1, b1, ..., r8, g8, b8]": coefficient-major
  in our words, the layout of the ``sh_light`` node's ``coefficients_rgb``.
  They are the *ambient* light: the main directional light is apart.
* ``ArLightEstimate_getEnvironmentalHdrMainLightDirection``: a normalised
  direction [x, y, z] in the world frame; [0, 1, 0] means "a light shining
  straight down from above", so the vector points from the scene *towards*
  the light.  ``..._getEnvironmentalHdrMainLightIntensity``: [r, g, b] >= 0.
* The world frame is right-handed (OpenGL's), +Y up (against gravity); its
  horizontal axes are wherever the session started.

What the API reference does not state is the SH basis (signs, normalisation,
order of the 9 functions).  Google's own samples define it by how they use
the array (hello_ar_java ``HelloArActivity.updateSphericalHarmonicsCoefficients``
and hello_ar_kotlin ``HelloArRenderer``, with the shader
``environmental_hdr.frag``): each coefficient ``a_i`` is multiplied by

    f = [0.282095, -0.325735, 0.325735, -0.325735, 0.273137,
         -0.273137, 0.078848, -0.273137, 0.136569]

("the normalized SH basis functions, the Lambertian 1/π and a cosine
convolution", following Filament) and the shader evaluates, for a world
normal n, ``E(n)/π = Σ_i f_i a_i P_i(n)`` with ``P = (1, y, z, x, yx, yz,
3z² − 1, zx, x² − y²)``.  Our irradiance of a lighting ``c`` is
``E(n)/π = Σ_i A_l(i) c_i Y_i(n)`` with ``Y_i = k_i P_i`` (Sloan's constants
k, SPEC section 1) and ``A = (1, 2/3, 1/4)``; and ``f_i = s_i k_i A_l(i)``
with ``s = (+, −, +, −, +, −, +, −, +)``.  So ARCore's coefficients are
radiance coefficients of the same orthonormal real SH with the
Condon–Shortley sign on the odd-m functions (i = 1, 3, 5, 7), in ARCore's
frame:

    c_i (ARCore frame) = s_i a_i,    then rotated into ours (below).

The main light, a distant light of normal irradiance I (the sample lights
with ``albedo/π · I · max(0, n·l)``), is a radiance impulse ``I δ(ω − l)``,
whose projection is ``c_i += I Y_i(l)``; it is added when given, since our
lighting has no separate directional light.

Frames: ours is Z up with +Y away from the photo's camera.
:data:`ARCORE_TO_WORLD` maps ARCore's (x, y, z) to ours as (x, −z, y): up to
up, and ARCore's −Z (where a camera with the identity pose looks) to our
+Y.  A photo whose camera looked elsewhere needs a yaw: if its horizontal
forward direction is ARCore's −Z turned by φ about +Y (counter-clockwise
seen from above), rotate the converted lighting by −φ about our +Z (the
``sh_light`` node's ``yaw_deg = −φ``).

Units are ARCore's (linear, relative to its camera exposure); the node's
``intensity`` rescales them to the photo's.
"""
from __future__ import annotations

import numpy as np

from .errors import InputError
from .sh import SH_COUNT, rotate_sh, sh_basis

#: Condon–Shortley signs that take ARCore's basis to ours (index i = l(l+1)+m).
ARCORE_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
#: ARCore world (x, y, z), +Y up, to ours (Z up): (x, y, z) -> (x, -z, y).
ARCORE_TO_WORLD = np.array([[1.0, 0.0, 0.0],
                            [0.0, 0.0, -1.0],
                            [0.0, 1.0, 0.0]])
#: The factors Google's ARCore samples multiply the 9 coefficients by before
#: their shader's polynomial (module notes); kept here for the tests.
ARCORE_SAMPLE_FACTORS = np.array([0.282095, -0.325735, 0.325735, -0.325735, 0.273137,
                                  -0.273137, 0.078848, -0.273137, 0.136569])


def arcore_direction_to_world(direction) -> np.ndarray:
    """An ARCore world-frame direction in our world frame, normalised.

    Parameters
    ----------
    direction : (3,) float
        ARCore world frame (+Y up), any non-zero length.

    Returns
    -------
    (3,) float64 unit vector, our world frame (Z up).

    Raises
    ------
    InputError
        A zero or non-finite vector.
    """
    d = np.asarray(direction, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if d.shape != (3,) or not np.isfinite(n) or n <= 0.0:
        raise InputError(f"ARCore main light direction: expected 3 finite numbers, not all 0, got {d.tolist()}")
    return ARCORE_TO_WORLD @ (d / n)


def from_arcore(coefficients, main_light_direction=None, main_light_intensity=None) -> np.ndarray:
    """RGB SH lighting in our convention from ARCore's Environmental HDR estimate.

    Parameters
    ----------
    coefficients : (27,) or (9, 3) float
        ``getEnvironmentalHdrAmbientSphericalHarmonics``: coefficient-major
        (r0, g0, b0, r1, …), ARCore's basis and world frame (module notes).
    main_light_direction : (3,) float, optional
        ``getEnvironmentalHdrMainLightDirection``: towards the light, ARCore
        world frame.  Needed when ``main_light_intensity`` is not zero.
    main_light_intensity : (3,) float, optional
        ``getEnvironmentalHdrMainLightIntensity``: linear R, G, B >= 0.
        None or zeros: the ambient light alone.

    Returns
    -------
    (9, 3) float64
        Radiance SH coefficients, our basis (SPEC section 1) and world frame
        (Z up, ARCore's −Z as +Y), column k = R, G, B, ARCore's units.

    Raises
    ------
    InputError
        Not 27 finite numbers; a negative or non-finite intensity; a zero
        direction with a non-zero intensity.
    """
    a = np.asarray(coefficients, dtype=np.float64)
    if a.size != 3 * SH_COUNT or not np.all(np.isfinite(a)):
        raise InputError(f"ARCore spherical harmonics: expected 27 finite numbers (r0, g0, b0, r1, …), "
                         f"got {a.size}")
    c = rotate_sh(ARCORE_SIGNS[:, None] * a.reshape(SH_COUNT, 3), ARCORE_TO_WORLD)
    if main_light_intensity is not None:
        i = np.asarray(main_light_intensity, dtype=np.float64).reshape(-1)
        if i.shape != (3,) or not np.all(np.isfinite(i)) or np.any(i < 0):
            raise InputError(f"ARCore main light intensity: expected 3 numbers >= 0 (r, g, b), got {i.tolist()}")
        if np.any(i > 0):
            if main_light_direction is None:
                raise InputError("ARCore main light: an intensity needs its direction")
            y = sh_basis(arcore_direction_to_world(main_light_direction)[None, :])[0]     # (9,)
            c = c + y[:, None] * i[None, :]
    return c


def to_arcore(c_rgb) -> np.ndarray:
    """Our RGB SH lighting in ARCore's layout: the inverse of :func:`from_arcore` (no main light).

    Parameters
    ----------
    c_rgb : (9, 3) float
        Radiance SH coefficients, our basis and world frame (Z up), columns R, G, B.

    Returns
    -------
    (27,) float64
        Coefficient-major (r0, g0, b0, r1, …), ARCore's basis (Condon–Shortley
        signs) and world frame (+Y up, our +Y as its −Z): what
        ``getEnvironmentalHdrAmbientSphericalHarmonics`` would give for this
        light, the directional part included in the harmonics.

    Raises
    ------
    InputError
        Not 9 x 3 finite numbers.
    """
    c = np.asarray(c_rgb, dtype=np.float64)
    if c.shape != (SH_COUNT, 3) or not np.all(np.isfinite(c)):
        raise InputError(f"RGB SH lighting: expected 9 x 3 finite numbers, got shape {c.shape}")
    a = ARCORE_SIGNS[:, None] * rotate_sh(c, ARCORE_TO_WORLD.T)
    return a.reshape(-1)
