"""The parametric facial-hair strand, section 3.5, Eqs. (3.7)-(3.9).

A strand ``F(p, n, l, w, r, theta, g)`` is a helix laid along the growth direction ``n`` from the
root ``p``, bent by a gravity-like sag, with a width tapering from ``w`` at the root to 0 at the
tip. The thesis's Eq. (3.7) multiplies the helix by ``(i-1) l / s`` (an index times a scale), so
its length grows with the square of the index; here every parameter means what Fig. 3.4 shows:

* ``t_i = i / s`` for ``i = 0..s`` (``s = 25`` segments, the thesis's resolution),
* helix along the local x axis, Eq. (3.8) made to start at the root::

      h_i = (l t_i,  r sin(theta i),  r (1 - cos(theta i)))

  ``l`` is the length of the helix axis, ``r`` the coil radius, ``theta`` the (signed) turn
  between two consecutive points,
* gravity-like sag, Eq. (3.9) as a parabola along a fixed down direction::

      G_i = g l t_i^2 / 2 * d,   d = (0, cos(alpha), -sin(alpha)),  alpha = 10 deg

  (image space: +y is down in the photo, -z toward the camera, so a sagging hair falls down and a
  little away from the skin),
* ``F_i = p + R(n) h_i + G_i`` with ``R(n) = [e1 e2 e3]``: ``e1 = n``,
  ``e2 = normalize(N x n)`` (``N`` the skin normal; ``normalize(ŷ x n)`` when ``n`` is ``N``),
  ``e3 = e1 x e2``.

All functions are vectorised over strands: parameters are ``(S,)`` arrays.
"""

from __future__ import annotations

import numpy as np
from lifelike.vectors import unit_rows

__all__ = ["SEGMENTS", "GRAVITY_ALPHA_DEG", "helix_frame", "strand_points", "growth_direction",
           "tangent_basis", "taper_widths"]

#: The thesis's resolution ``s`` (points per strand minus one).
SEGMENTS = 25
#: The thesis's ``alpha`` of Eq. (3.9), degrees.
GRAVITY_ALPHA_DEG = 10.0


def tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents ``(t1, t2)`` of the skin at each root, ``t1`` nearest image +x.

    Parameters
    ----------
    normals : (S, 3) float
        Unit skin normals.

    Returns
    -------
    t1, t2 : (S, 3) float
        ``t1`` is image +x projected on the tangent plane; ``t2 = N x t1``.
    """
    normals = unit_rows(np.asarray(normals, float))
    ref = np.zeros_like(normals)
    ref[:, 0] = 1.0
    # Degenerate when the normal is along x: fall back to image +y.
    bad = np.abs(normals[:, 0]) > 0.99
    ref[bad] = (0.0, 1.0, 0.0)
    t1 = unit_rows(ref - np.sum(ref * normals, axis=1, keepdims=True) * normals)
    t2 = np.cross(normals, t1)
    return t1, t2


def growth_direction(normals: np.ndarray, azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Growth direction ``n = cos(b) (cos(a) t1 + sin(a) t2) + sin(b) N``.

    Parameters
    ----------
    normals : (S, 3) float
        Unit skin normals ``N`` at the roots.
    azimuth : (S,) float
        Angle ``a`` in the tangent plane from ``t1`` (radians).
    elevation : (S,) float
        Angle ``b`` above the skin (radians): ``pi/2`` grows along the normal (the thesis's
        default), 0 along the surface tangent (its eyebrows).

    Returns
    -------
    (S, 3) float
        Unit growth directions.
    """
    normals = unit_rows(np.asarray(normals, float))
    t1, t2 = tangent_basis(normals)
    a = np.asarray(azimuth, float)[:, None]
    b = np.asarray(elevation, float)[:, None]
    return unit_rows(np.cos(b) * (np.cos(a) * t1 + np.sin(a) * t2) + np.sin(b) * normals)


def helix_frame(direction: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The rotation ``R(n)`` of Eq. (3.7), columns ``e1 = n, e2, e3``.

    Parameters
    ----------
    direction : (S, 3) float
        Unit growth directions ``n``.
    normals : (S, 3) float
        Unit skin normals ``N``.

    Returns
    -------
    (S, 3, 3) float
        ``R[:, :, k]`` is the k-th local axis in image space.
    """
    e1 = unit_rows(np.asarray(direction, float))
    e2 = np.cross(np.asarray(normals, float), e1)
    weak = np.linalg.norm(e2, axis=1) < 1e-6
    if np.any(weak):
        e2[weak] = np.cross(np.array([0.0, 1.0, 0.0]), e1[weak])
        still = np.linalg.norm(e2, axis=1) < 1e-6
        e2[still] = np.cross(np.array([1.0, 0.0, 0.0]), e1[still])
    e2 = unit_rows(e2)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=2)


def strand_points(roots: np.ndarray, frames: np.ndarray, length, radius, theta, gravity,
                  *, segments: int = SEGMENTS, alpha_deg: float = GRAVITY_ALPHA_DEG) -> np.ndarray:
    """Points ``F_i`` of each strand, Eqs. (3.7)-(3.9) as written in the module docstring.

    Parameters
    ----------
    roots : (S, 3) float
        Root positions ``p``.
    frames : (S, 3, 3) float
        ``R(n)`` from :func:`helix_frame`.
    length, radius, theta, gravity : (S,) float or scalar
        ``l``, ``r``, ``theta`` (radians per point) and ``g``.
    segments : int
        ``s``; each strand gets ``s + 1`` points.
    alpha_deg : float
        Tilt of the gravity direction toward the camera.

    Returns
    -------
    (S, s + 1, 3) float
        Strand points, root first.
    """
    roots = np.asarray(roots, float)
    n = roots.shape[0]
    l, r, th, g = (np.broadcast_to(np.asarray(v, float), (n,))[:, None] for v in (length, radius, theta, gravity))
    i = np.arange(segments + 1, dtype=float)[None, :]
    t = i / segments
    # (S, K, 3): explicit sums are several times faster than einsum at these sizes.
    pts = (roots[:, None, :] + (l * t)[:, :, None] * frames[:, None, :, 0]
           + (r * np.sin(th * i))[:, :, None] * frames[:, None, :, 1]
           + (r * (1.0 - np.cos(th * i)))[:, :, None] * frames[:, None, :, 2])
    a = np.deg2rad(alpha_deg)
    down = np.array([0.0, np.cos(a), -np.sin(a)])
    return pts + (g * l * t * t / 2.0)[:, :, None] * down


def taper_widths(width, segments: int = SEGMENTS) -> np.ndarray:
    """Widths tapering linearly from ``w`` at the root to 0 at the tip (section 3.5's cylinders).

    Parameters
    ----------
    width : (S,) float
        Root width ``w`` per strand.

    Returns
    -------
    (S, s + 1) float
    """
    w = np.asarray(width, float).reshape(-1, 1)
    return w * (1.0 - np.arange(segments + 1) / segments)[None, :]
