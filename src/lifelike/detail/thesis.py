"""The thesis's depth estimation, section 2.5.1: one depth scale per wrinkle, Eqs. (2.9)-(2.10).

Each wrinkle ``k`` moves its pixels along their normals by ``d_i = n_i d_k DT_i`` (Eq. (2.9)); on the
pixel grid only the camera-axis part moves (the vertex stays on its pixel), ``dz_i = n_z,i d_k DT_i``.
``d_k`` minimises the photometric energy (Eq. (2.10)) over the wrinkle's pixels and their 1-pixel
rim, with the normals recomputed from the displaced surface.

The wrinkles are independent, so all ``d_k`` are solved together by a vectorised Gauss-Newton on
the scalar unknowns (per-wrinkle sums by ``bincount``): no process pool, and the result cannot
depend on a number of workers.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

from lifelike.detail._shading import masked_gradient, shade_gradients, shade_jacobian

__all__ = ["wrinkle_depths"]


def wrinkle_depths(pixels: np.ndarray, albedo: np.ndarray, p0: np.ndarray, q0: np.ndarray,
                   coefficients: np.ndarray, labels: np.ndarray, basis: np.ndarray, region: np.ndarray,
                   *, iterations: int = 8, max_depth: float | None = None, rim: float = 1.5,
                   min_depth: float | None = None, return_energy: bool = False):
    """Depth scales ``d_k`` of Eq. (2.10) for all wrinkles at once: ``dz = d_k basis`` on wrinkle ``k``.

    Parameters
    ----------
    pixels, albedo : (h, w, 3) float
    p0, q0 : (h, w) float
        Coarse gradients.
    coefficients : (3, 9) float
    labels : (h, w) int
        Wrinkle index per pixel (0..K-1), -1 elsewhere.
    basis : (h, w) float
        Displacement per unit depth: ``n_z DT`` for Eq. (2.9) (DT of Eq. (2.8), n_z < 0), or any
        profile; only its values on wrinkle pixels are used.
    region : (h, w) bool
        The surface's mask (displacement is 0 outside).
    iterations : int
        Gauss-Newton steps.
    max_depth : float, optional
        Clamp of ``|d_k|`` (pixels), against runaway scales on wrinkles the light cannot see.
    rim : float
        Pixels within this distance of a wrinkle count in its energy (their normals change).
    min_depth : float, optional
        Lower clamp of ``d_k`` (0: valleys only); default ``-max_depth``.

    Returns
    -------
    depths : (K,) float64
        ``d_k`` in pixel units (positive: the centre sinks).
    gains : (K,) float64
        Energy of the wrinkle's pixels at ``d = 0`` minus at ``d_k``.
    energies : (K,) float64
        Only with ``return_energy``: the energy of the wrinkle's pixels at ``d = 0`` (so
        ``gains / energies`` is the relative gain).
    """
    k_count = int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0
    if k_count == 0:
        return (np.zeros(0),) * (3 if return_energy else 2)
    # every pixel whose normal a wrinkle changes (its pixels and their 1-pixel rim) belongs to it
    dist, (ri, ci) = ndi.distance_transform_edt(labels < 0, return_indices=True)
    owner = np.where(dist <= rim, labels[ri, ci], -1)
    owner[~region] = -1
    sel = owner >= 0
    own = owner[sel]
    basis = np.where(labels >= 0, basis, 0.0)
    bx, by = masked_gradient(basis, region)
    img, rho = pixels[sel], albedo[sel]
    p0s, q0s, bxs, bys = p0[sel], q0[sel], bx[sel], by[sel]
    d = np.zeros(k_count)

    def energy(dk: np.ndarray) -> np.ndarray:
        s = shade_gradients(p0s + dk[own] * bxs, q0s + dk[own] * bys, coefficients)
        e = np.sum((img - rho * s) ** 2, axis=1)
        return np.bincount(own, e, minlength=k_count)

    e0 = energy(d)
    e_d = e0
    lo = -np.inf if min_depth is None and max_depth is None else (-max_depth if min_depth is None else min_depth)
    hi = np.inf if max_depth is None else max_depth
    for _ in range(iterations):
        p, q = p0s + d[own] * bxs, q0s + d[own] * bys
        s, s_p, s_q = shade_jacobian(p, q, coefficients)
        r = img - rho * s
        j = rho * (s_p * bxs[:, None] + s_q * bys[:, None])
        num = np.bincount(own, np.sum(j * r, axis=1), minlength=k_count)
        den = np.bincount(own, np.sum(j * j, axis=1), minlength=k_count)
        step = np.where(den > 1e-12, num / np.maximum(den, 1e-12), 0.0)
        trial = np.clip(d + step, lo, hi)
        # keep a step only where it lowers that wrinkle's energy (monotone, per wrinkle)
        e_t = energy(trial)
        better = e_t < e_d
        d = np.where(better, trial, d)
        e_d = np.where(better, e_t, e_d)
        if not better.any():
            break
    return (d, e0 - e_d, e0) if return_energy else (d, e0 - e_d)
