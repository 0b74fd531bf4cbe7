"""Per-wrinkle model, sections 2.4.2 and 2.5: parabola fit, projections, dP, dC, h, w and DT.

Each cluster ``k`` of wrinkle pixels gets ``f(x) = a x^2 + b x + c`` (Eq. (2.2)), fitted in image
coordinates; when the cluster's dominant image derivative is along x (the furrow runs up-down), the
axes are swapped and ``x = f(y)`` is fitted instead, so the curve is a function. The projection of a
pixel on the curve (Eqs. (2.4)-(2.7)) is the *closest point* on the parabola: the root of the cubic
``(x - x0) + (f(x) - y0) f'(x) = 0``, found by safeguarded Newton steps from ``x0``. Unlike the
thesis's closed form (2.6), which divides by ``2a``, this is exact for a straight line (``a = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Wrinkle", "WrinkleGeometry", "fit_parabola", "closest_point", "wrinkle_geometry", "detail_map_values"]


@dataclass(frozen=True)
class Wrinkle:
    """One detected wrinkle (one 8-connected cluster).

    Attributes
    ----------
    pixels : (R, 2) int64
        ``(col, row)`` of the cluster's pixels (full-resolution image space).
    a, b, c : float
        Eq. (2.2) coefficients, in image coordinates (of ``x -> y``, or ``y -> x`` if ``swapped``).
    swapped : bool
        The axes were swapped (dominant derivative in x).
    centroid : (2,) float64
        Eq. (2.3), ``(x_c, y_c)``.
    height : float
        ``h``: largest distance along the curve's projection from the centroid's projection, px.
    width : float
        ``w``: largest perpendicular distance ``dP`` of a pixel to the curve, px.
    depth : float
        Depth of the wrinkle, pixel units (positive = furrow): the thesis's scale ``d_k`` of
        Eq. (2.9), or for the residual method the largest solved displacement on the cluster.
    energy_gain : float
        Photometric energy of the wrinkle's pixels without it minus with it (> 0: it helps).
    """

    pixels: np.ndarray
    a: float
    b: float
    c: float
    swapped: bool
    centroid: np.ndarray
    height: float
    width: float
    depth: float = 0.0
    energy_gain: float = 0.0

    @property
    def n_pixels(self) -> int:
        return int(self.pixels.shape[0])

    def curve(self, samples: int = 64) -> np.ndarray:
        """Points ``(samples, 2)`` ``(x, y)`` of the fitted curve over the cluster's extent."""
        u = self.pixels[:, 1 if self.swapped else 0].astype(float)
        t = np.linspace(u.min(), u.max(), samples)
        f = self.a * t * t + self.b * t + self.c
        return np.column_stack([f, t] if self.swapped else [t, f])


@dataclass(frozen=True)
class WrinkleGeometry:
    """One cluster's curve and its pixels' distances to it (sections 2.4.2 and 2.5).

    Attributes
    ----------
    a, b, c : float
        Eq. (2.2) coefficients, in image coordinates (of ``x -> y``, or ``y -> x`` if swapped).
    centroid : (2,) float64
        Eq. (2.3), ``(x_c, y_c)``.
    d_p : (R,) float64
        ``dP``: distance of each pixel to its projection on the curve.
    d_c : (R,) float64
        ``dC``: distance along the curve from each pixel's projection to the centroid's.
    height : float
        ``h = max dC`` (at least 1e-6), px.
    width : float
        ``w = max dP`` (at least 1e-6), px.
    """

    a: float
    b: float
    c: float
    centroid: np.ndarray
    d_p: np.ndarray
    d_c: np.ndarray
    height: float
    width: float

    def detail_map(self) -> np.ndarray:
        """DT of Eq. (2.8) on the cluster's pixels (:func:`detail_map_values`)."""
        return detail_map_values(self.d_p, self.d_c, self.height, self.width)


def fit_parabola(u: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``v = a u^2 + b u + c`` (Eq. (2.2)), conditioned by centring ``u``.

    Fewer than 3 distinct ``u`` values give a line (or a constant): ``a = 0``.
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    uc = float(u.mean())
    t = u - uc
    distinct = np.unique(u).size
    degree = 2 if distinct >= 3 else (1 if distinct == 2 else 0)
    coef = np.zeros(3)
    coef[2 - degree:] = np.polyfit(t, v, degree) if degree > 0 else [v.mean()]
    a2, b2, c2 = coef
    # back to image coordinates: a (u - uc)^2 + b2 (u - uc) + c2
    return float(a2), float(b2 - 2 * a2 * uc), float(a2 * uc * uc - b2 * uc + c2)


def closest_point(a: float, b: float, c: float, u0: np.ndarray, v0: np.ndarray, *, iterations: int = 30) -> np.ndarray:
    """Foot of the perpendicular from ``(u0, v0)`` to ``v = a u^2 + b u + c`` (Eqs. (2.4)-(2.7)).

    Newton on ``g(u) = (u - u0) + (f(u) - v0) f'(u)`` with the step's denominator kept positive
    (``1 + f'^2`` when the true one is not), starting from ``u0``: converges to the nearest
    stationary point, which for pixels of the cluster (near their own curve) is the closest point.

    Returns
    -------
    (n,) float64
        The ``u`` of the projection; its ``v`` is ``f(u)`` (Eq. (2.7)).
    """
    u = np.asarray(u0, float).copy()
    v0 = np.asarray(v0, float)
    for _ in range(iterations):
        f = a * u * u + b * u + c
        fp = 2 * a * u + b
        g = (u - u0) + (f - v0) * fp
        gp = 1 + fp * fp + 2 * a * (f - v0)
        gp = np.where(gp > 1e-3, gp, 1 + fp * fp)
        step = g / gp
        u -= step
        if np.all(np.abs(step) < 1e-9):
            break
    return u


def wrinkle_geometry(pixels: np.ndarray, swapped: bool) -> WrinkleGeometry:
    """Fit one cluster: Eq. (2.2) curve, Eq. (2.3) centroid, dP, dC, h and w.

    Parameters
    ----------
    pixels : (R, 2) int or float
        ``(x, y)`` of the cluster, ``R >= 3``.
    swapped : bool

    Returns
    -------
    WrinkleGeometry
    """
    xy = np.asarray(pixels, float)
    u, v = (xy[:, 1], xy[:, 0]) if swapped else (xy[:, 0], xy[:, 1])
    a, b, c = fit_parabola(u, v)
    centroid = xy.mean(axis=0)
    uc, vc = (centroid[1], centroid[0]) if swapped else (centroid[0], centroid[1])
    up = closest_point(a, b, c, u, v)
    vp = a * up * up + b * up + c
    ucp = closest_point(a, b, c, np.array([uc]), np.array([vc]))[0]
    vcp = a * ucp * ucp + b * ucp + c
    d_p = np.hypot(u - up, v - vp)
    d_c = np.hypot(up - ucp, vp - vcp)
    return WrinkleGeometry(a=a, b=b, c=c, centroid=centroid, d_p=d_p, d_c=d_c,
                           height=float(max(d_c.max(), 1e-6)), width=float(max(d_p.max(), 1e-6)))


def detail_map_values(d_p: np.ndarray, d_c: np.ndarray, h: float, w: float) -> np.ndarray:
    """Eq. (2.8), ``DT = (1 - dC/h) (-exp(-dP/w))``, rescaled to [-1, 1] over the cluster.

    The rescaling (the thesis: "it is important to normalize DT between -1 and 1") maps the
    cluster's deepest value (on the curve at the centroid) to -1, where the furrow sinks, and its
    shallowest to +1, the rim that lifts. A cluster whose DT is constant gives -1 everywhere.
    """
    dt = (1.0 - d_c / h) * (-np.exp(-d_p / w))
    lo, hi = float(dt.min()), float(dt.max())
    if hi - lo < 1e-12:
        return -np.ones_like(dt)
    return 2.0 * (dt - lo) / (hi - lo) - 1.0
