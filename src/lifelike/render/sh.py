"""Second-order spherical harmonics: the basis ``Y(n)`` of Eq. (2.1) and Lambertian shading.

The basis is the real, orthonormal SH basis on the unit sphere (``int Y_i Y_j dw = delta_ij``),
evaluated on image-space normals ``n = (x, y, z)`` (x right, y down, z away from the camera), in
this order (Ramamoorthi & Hanrahan 2001, with their constants):

====  ==========  =====================================
 k     (l, m)      Y_k(n)
====  ==========  =====================================
 0     (0, 0)      0.282095
 1     (1, -1)     0.488603 y
 2     (1, 0)      0.488603 z
 3     (1, 1)      0.488603 x
 4     (2, -2)     1.092548 x y
 5     (2, -1)     1.092548 y z
 6     (2, 0)      0.315392 (3 z^2 - 1)
 7     (2, 1)      1.092548 x z
 8     (2, 2)      0.546274 (x^2 - y^2)
====  ==========  =====================================

Eq. (2.1) is ``I = rho (l . Y(n))``: the coefficients ``l`` are those of the *irradiance* (the
Lambertian kernel's factors ``pi, 2 pi / 3, pi / 4`` are folded into ``l``), see
:func:`directional_light`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SH_CONSTANTS", "LAMBERT_BANDS", "sh_basis", "shading", "shade", "directional_light"]

_C0 = 0.5 / np.sqrt(np.pi)
_C1 = np.sqrt(3.0 / (4.0 * np.pi))
_C2 = np.sqrt(15.0 / (4.0 * np.pi))
_C20 = np.sqrt(5.0 / (16.0 * np.pi))
_C22 = np.sqrt(15.0 / (16.0 * np.pi))

#: The constant in front of each basis function, in basis order.
SH_CONSTANTS = np.array([_C0, _C1, _C1, _C1, _C2, _C2, _C20, _C2, _C22])
_CHUNK = 1 << 18
#: Lambertian (clamped-cosine) convolution factor of each basis function's band.
LAMBERT_BANDS = np.array([np.pi] + [2.0 * np.pi / 3.0] * 3 + [np.pi / 4.0] * 5)


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """The 9 real second-order SH basis functions ``Y(n)`` of Eq. (2.1).

    Parameters
    ----------
    normals : (..., 3) float
        Unit normals (not renormalised here: zero normals give ``Y = (0.282, 0, ...)`` minus
        ``0.315`` in ``Y_6``; mask them out).

    Returns
    -------
    (..., 9) float64
        Basis values in the order of the module table.
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.shape[-1] != 3:
        raise ValueError(f"normals must have a last axis of 3, got shape {n.shape}")
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    out = np.empty(n.shape[:-1] + (9,))
    out[..., 0] = _C0
    out[..., 1] = _C1 * y
    out[..., 2] = _C1 * z
    out[..., 3] = _C1 * x
    out[..., 4] = _C2 * x * y
    out[..., 5] = _C2 * y * z
    out[..., 6] = _C20 * (3.0 * z * z - 1.0)
    out[..., 7] = _C2 * x * z
    out[..., 8] = _C22 * (x * x - y * y)
    return out


def _coefficients(coefficients: np.ndarray) -> np.ndarray:
    l = np.asarray(coefficients, dtype=np.float64)
    if l.shape == (9,):
        l = np.broadcast_to(l, (3, 9))
    if l.shape != (3, 9):
        raise ValueError(f"coefficients must be (3, 9) or (9,), got shape {l.shape}")
    return l


def shading(normals: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """The shading ``l . Y(n)`` per colour channel (Eq. (2.1) without the albedo).

    Parameters
    ----------
    normals : (..., 3) float
    coefficients : (3, 9) or (9,) float
        Per-channel SH coefficients (a single row is used for all three channels).

    Returns
    -------
    (..., 3) float64
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.shape[-1] != 3:
        raise ValueError(f"normals must have a last axis of 3, got shape {n.shape}")
    lt = _coefficients(coefficients).T
    flat = n.reshape(-1, 3)
    out = np.empty((flat.shape[0], 3))
    for a in range(0, flat.shape[0], _CHUNK):  # the (k, 9) basis of a 16 MP image would be 1.2 GB
        out[a : a + _CHUNK] = sh_basis(flat[a : a + _CHUNK]) @ lt
    return out.reshape(n.shape[:-1] + (3,))


def shade(normals: np.ndarray, coefficients: np.ndarray, albedo: np.ndarray) -> np.ndarray:
    """Lambertian radiance ``I = rho (l . Y(n))`` of Eq. (2.1), per colour channel.

    Parameters
    ----------
    normals : (..., 3) float
        Unit normals.
    coefficients : (3, 9) or (9,) float
        SH coefficients in the basis of :func:`sh_basis`.
    albedo : (..., 3) or (3,) float
        Albedo ``rho``, broadcast against ``normals``.

    Returns
    -------
    (..., 3) float64
        Not clipped: negative shading (a light that the 9 terms ring into) stays negative.
    """
    return np.asarray(albedo, dtype=np.float64) * shading(normals, coefficients)


def directional_light(direction, colour=(1.0, 1.0, 1.0), ambient=0.0) -> np.ndarray:
    """SH coefficients ``(3, 9)`` of a distant light plus a constant ambient term.

    The irradiance of a unit directional light, ``max(0, n . d)``, projected on the 9 terms:
    ``l_k = A_k Y_k(d)`` (``A = LAMBERT_BANDS``), times ``colour``; ``ambient`` adds a uniform
    shading of that value (per channel if a triple).

    Parameters
    ----------
    direction : (3,) float
        Direction *toward* the light in image space (e.g. ``(0, 0, -1)``: from the camera).
    colour : float or (3,) float
    ambient : float or (3,) float

    Returns
    -------
    (3, 9) float64
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    lobe = LAMBERT_BANDS * sh_basis(d)
    colour = np.broadcast_to(np.asarray(colour, dtype=np.float64), (3,))
    ambient = np.broadcast_to(np.asarray(ambient, dtype=np.float64), (3,))
    l = colour[:, None] * lobe[None, :]
    l[:, 0] += ambient / _C0
    return l
