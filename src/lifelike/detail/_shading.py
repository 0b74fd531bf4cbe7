"""Shading helpers shared by both detail methods: depth gradients, normals, Eq. (2.1) and its Jacobian.

A pixel-aligned surface is a depth image ``z(x, y)`` (image space, z away from the camera). Its
camera-facing normal is ``n = (p, q, -1) / sqrt(1 + p^2 + q^2)`` with ``p = dz/dx, q = dz/dy``.
The detail stages never recompute the coarse normals from the coarse depth (the coarse surface's
own normals are what the lighting was fitted with); they add the gradient of the *displacement* to
the gradient implied by the coarse normal, ``p = p0 + d(dz)/dx``, so a zero displacement gives
exactly the coarse shading.
"""

from __future__ import annotations

import numpy as np

from lifelike.render.sh import SH_CONSTANTS

__all__ = [
    "gradients_from_normals",
    "normals_from_gradients",
    "masked_gradient",
    "shade_gradients",
    "shade_jacobian",
    "photometric_energy",
]

#: Normals flatter than this toward the camera are clamped (silhouette pixels).
_MIN_NZ = 0.05


def gradients_from_normals(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth gradients ``(p, q)`` implied by camera-facing unit normals ``(..., 3)``."""
    nz = np.minimum(normals[..., 2], -_MIN_NZ)
    return -normals[..., 0] / nz, -normals[..., 1] / nz


def normals_from_gradients(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Unit normals ``(..., 3)`` facing the camera (negative z) of a surface with gradients ``p, q``."""
    n = np.stack([p, q, -np.ones_like(p)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def masked_gradient(field: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of ``field`` (h, w) treating pixels outside ``mask`` as 0.

    The depth solvers (:mod:`lifelike.detail.thesis`, :mod:`lifelike.detail.profile`) differentiate
    their bases with it too, so the normals of the output are the normals the solvers saw.
    """
    f = np.where(mask, field, 0.0)
    pad = np.pad(f, 1)
    gx = 0.5 * (pad[1:-1, 2:] - pad[1:-1, :-2])
    gy = 0.5 * (pad[2:, 1:-1] - pad[:-2, 1:-1])
    return gx, gy


def shade_gradients(p: np.ndarray, q: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Eq. (2.1) without albedo: ``l . Y(n(p, q))`` per channel, shape ``p.shape + (3,)``.

    Evaluated as the quadratic form of :func:`_quadratic_form` on the normal's components (equal to
    ``sh_basis(n) @ l.T`` to 1e-15; 2.3x cheaper, no (..., 9) basis array): the profile fits call it
    for every trial depth.
    """
    k, b, a = _quadratic_form(coefficients)
    x, y, z, _ = _unit_normal(p, q)
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    out = np.empty(np.shape(x) + (3,))
    for c in range(3):
        m = a[c]
        out[..., c] = (k[c] + b[c, 0] * x + b[c, 1] * y + b[c, 2] * z + m[0, 0] * xx + m[1, 1] * yy + m[2, 2] * zz
                       + 2.0 * (m[0, 1] * xy + m[0, 2] * xz + m[1, 2] * yz))
    return out


def _unit_normal(p: np.ndarray, q: np.ndarray):
    """Components of ``n = (p, q, -1) / |(p, q, -1)|`` and ``|(p, q, -1)|``, as separate arrays."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    length = np.sqrt(1.0 + p * p + q * q)
    return p / length, q / length, -1.0 / length, length


def _quadratic_form(coefficients: np.ndarray):
    """Eq. (2.1)'s shading as ``s_c(n) = k_c + b_c . n + n^T A_c n`` per channel (second-order SH
    is a quadratic in the normal), in :func:`lifelike.render.sh.sh_basis`'s convention."""
    l = np.broadcast_to(np.asarray(coefficients, float), (3, 9)) * SH_CONSTANTS
    b = l[:, [3, 1, 2]]
    a = np.zeros((3, 3, 3))
    a[:, 0, 0], a[:, 1, 1], a[:, 2, 2] = l[:, 8], -l[:, 8], 3.0 * l[:, 6]
    a[:, 0, 1] = a[:, 1, 0] = 0.5 * l[:, 4]
    a[:, 1, 2] = a[:, 2, 1] = 0.5 * l[:, 5]
    a[:, 0, 2] = a[:, 2, 0] = 0.5 * l[:, 7]
    return l[:, 0] - l[:, 6], b, a


def shade_jacobian(p: np.ndarray, q: np.ndarray, coefficients: np.ndarray):
    """Shading and its derivatives with respect to the depth gradients.

    Analytic: with ``v = (p, q, -1)``, ``n = v / |v|`` and ``s = k + b.n + n^T A n``,
    ``ds/dp = (g_x - (g . n) n_x) / |v|`` with ``g = b + 2 A n`` (and likewise for ``q``).

    Returns
    -------
    s, s_p, s_q : (..., 3) float64
        ``l . Y(n)``, ``d/dp`` and ``d/dq`` of it.
    """
    k, b, a = _quadratic_form(coefficients)
    x, y, z, length = _unit_normal(p, q)
    s, s_p, s_q = (np.empty(np.shape(x) + (3,)) for _ in range(3))
    for c in range(3):
        m = a[c]
        # gradient of s_c in n, g = b + 2 A n, component by component
        gx = b[c, 0] + 2.0 * (m[0, 0] * x + m[0, 1] * y + m[0, 2] * z)
        gy = b[c, 1] + 2.0 * (m[1, 0] * x + m[1, 1] * y + m[1, 2] * z)
        gz = b[c, 2] + 2.0 * (m[2, 0] * x + m[2, 1] * y + m[2, 2] * z)
        gn = gx * x + gy * y + gz * z
        s[..., c] = k[c] + 0.5 * (b[c, 0] * x + b[c, 1] * y + b[c, 2] * z + gn)  # n.b + n^T A n = (n.b + n.g) / 2
        s_p[..., c] = (gx - gn * x) / length
        s_q[..., c] = (gy - gn * y) / length
    return s, s_p, s_q


def photometric_energy(pixels: np.ndarray, albedo: np.ndarray, shading: np.ndarray, mask: np.ndarray) -> float:
    """Eq. (2.10)'s photometric term, as a mean: ``mean_i ||I_i - rho_i (l . Y(n_i))||^2`` over ``mask``.

    The thesis sums; a mean makes photos of different sizes and regions of different areas
    comparable (Table 2.2's ``tot`` and ``wri`` columns). Image values are in [0, 1].
    """
    if not np.any(mask):
        return float("nan")
    r = pixels[mask] - albedo[mask] * shading[mask]
    return float(np.mean(np.sum(r * r, axis=-1)))
