"""Furrow profiles along detected centre lines: the default method's depth model.

Beyond the thesis: DT (Eq. (2.8)) is defined only on the detected pixels and is not the shape of a
furrow. Here each wrinkle ``k`` is a valley along its centre line (the ridge of the line energy,
:func:`lifelike.detail.detect.line_ridges`)::

    dz(x) = d_k exp(-D_k(x)^2 / (2 s_k^2))

with ``D_k`` the distance to the centre line and ``d_k >= 0`` (wrinkles sink). The depth ``d_k`` is solved by the vectorised
Gauss-Newton of :func:`lifelike.detail.thesis.wrinkle_depths` (Eq. (2.10) with the normals of the
displaced surface) for each width ``s`` of a small ladder, and each wrinkle keeps the width that
lowers its energy most. Two numbers per wrinkle cannot turn albedo gradients into drifting relief,
which a free per-pixel solve over a wide band does (docs/DESIGN.md).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

from lifelike.detail.thesis import wrinkle_depths

__all__ = ["fit_profiles"]


def fit_profiles(pixels: np.ndarray, albedo: np.ndarray, p0: np.ndarray, q0: np.ndarray, coefficients: np.ndarray,
                 ridges: np.ndarray, region: np.ndarray, *, widths: tuple[float, ...], reach: float = 3.0,
                 iterations: int = 4, max_depth: float | None = None, aspect: float = 1.0):
    """Depth and width of every wrinkle's valley profile.

    Parameters
    ----------
    pixels, albedo : (h, w, 3) float
    p0, q0 : (h, w) float
        Coarse gradients.
    coefficients : (3, 9) float
    ridges : (h, w) int
        Wrinkle index of each centre-line pixel (0..K-1), -1 elsewhere.
    region : (h, w) bool
        Where relief may be.
    widths : tuple of float
        Candidate profile widths ``s`` (pixels).
    reach : float
        The profile extends to ``reach * max(widths)`` from the centre line.
    aspect : float
        Largest depth / width of a profile (skin folds, not cuts: steeper fits are clamped).

    Returns
    -------
    dz : (h, w) float64
        The fitted relief (0 where no wrinkle, or where its best depth does not lower the energy).
    owner : (h, w) int64
        Wrinkle of each pixel of the profiles' support, -1 elsewhere.
    depths, widths_k, gains : (K,) float64
        ``d_k`` (pixels), ``s_k`` (pixels) and the energy gain of each wrinkle.
    """
    k_count = int(ridges.max()) + 1 if ridges.size and ridges.max() >= 0 else 0
    dz = np.zeros(region.shape)
    if k_count == 0:
        empty = np.zeros(0)
        return dz, np.full(region.shape, -1, np.int64), empty, empty, empty
    dist, (ri, ci) = ndi.distance_transform_edt(ridges < 0, return_indices=True)
    owner = np.where((dist <= reach * max(widths)) & region, ridges[ri, ci], -1)
    best_gain = np.full(k_count, -np.inf)
    best_depth = np.zeros(k_count)
    best_width = np.zeros(k_count)
    for s in widths:
        basis = np.exp(-0.5 * (dist / s) ** 2)
        support = np.where(dist <= reach * s, owner, -1)
        d, gain = wrinkle_depths(pixels, albedo, p0, q0, coefficients, support, basis, region,
                                 iterations=iterations, rim=1.5, min_depth=0.0,
                                 max_depth=aspect * s if max_depth is None else min(max_depth, aspect * s))
        better = gain > best_gain
        best_gain[better], best_depth[better], best_width[better] = gain[better], d[better], s
    ok = best_gain > 0
    # compose the kept profiles by their maximum, each from its own distance map, so two
    # neighbouring wrinkles never leave a seam (a jump of the relief where their supports meet)
    h, w = region.shape
    for k in np.flatnonzero(ok & (best_depth > 0)):
        rows, cols = np.nonzero(ridges == k)
        m = int(np.ceil(reach * best_width[k])) + 1
        r0, r1 = max(rows.min() - m, 0), min(rows.max() + m + 1, h)
        c0, c1 = max(cols.min() - m, 0), min(cols.max() + m + 1, w)
        d_k = ndi.distance_transform_edt(ridges[r0:r1, c0:c1] != k)
        prof = best_depth[k] * np.exp(-0.5 * (d_k / best_width[k]) ** 2)
        prof[d_k > reach * best_width[k]] = 0.0
        np.maximum(dz[r0:r1, c0:c1], prof, out=dz[r0:r1, c0:c1])
    dz[~region] = 0.0
    return dz, owner, best_depth, best_width, best_gain
