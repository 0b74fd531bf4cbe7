"""Gaussian-weighted total-variation smoothing of transferred displacements (section 4.6.2, Eq. (4.8)).

We minimise, per blendshape, over the displacements ``d`` (the expression, not the face: the
target's own relief rides on ``v(0)`` untouched, Eq. (4.7))::

    E(d) = lambda/2 sum_i |d_i - d~_i|^2 + sum_{l=1..L} g_l sum_i sum_{j in N_l(i)} |d_i - d_j|

with ``N_l`` the vertices exactly ``l`` rings away (disjoint levels, as in the thesis) and the
Gaussian level weight ``g_l = exp(-(l - 1)^2 / (2 sigma^2))`` (the thesis's ``1 / (omega_l omega_d)``).
The data term, which Eq. (4.8) leaves implicit, keeps the expression from flattening. Landmark
vertices are not smoothed. The minimiser is found by iteratively reweighted least squares: each
pass freezes ``w_ij = g_l / max(|d_i - d_j|, delta)`` and relaxes the quadratic with Jacobi steps,
on the vertices the shape actually moves (plus ``L`` rings), so a local blendshape costs little.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from lifelike.rig.geometry import ring_edges, vertex_adjacency

__all__ = ["TVSmoother"]


@dataclass(frozen=True)
class _Edges:
    i: np.ndarray
    j: np.ndarray
    g: np.ndarray


class TVSmoother:
    """Precomputed ring neighbourhoods of one target mesh; :meth:`smooth` applies Eq. (4.8).

    Parameters
    ----------
    triangles : (m, 3) int
    n_vertices : int
    levels : int
        ``L``, the number of geodesic rings.
    sigma : float
        Width of the Gaussian level weight, in rings.
    data_weight : float
        ``lambda`` in units of the shape's largest displacement (dimensionless): larger keeps more
        of the transferred shape.
    iterations : int
        IRLS reweightings (each followed by ``sweeps`` Jacobi steps).
    fixed : (k,) int, optional
        Vertices kept exactly (the landmarks).
    """

    def __init__(self, triangles, n_vertices: int, *, levels: int = 2, sigma: float = 1.0,
                 data_weight: float = 4.0, iterations: int = 3, sweeps: int = 2, fixed=None):
        adj = vertex_adjacency(np.asarray(triangles), n_vertices)
        rings = ring_edges(adj, levels)
        g = [np.full(len(e), np.exp(-((l) ** 2) / (2 * sigma**2))) for l, e in enumerate(rings)]
        e = np.concatenate(rings)
        self._edges = _Edges(e[:, 0], e[:, 1], np.concatenate(g))
        self._adjacency = adj
        self.n_vertices = int(n_vertices)
        self.levels = levels
        self.data_weight = float(data_weight)
        self.iterations = int(iterations)
        self.sweeps = int(sweeps)
        self._free = np.ones(n_vertices, bool)
        if fixed is not None:
            self._free[np.asarray(fixed, np.int64)] = False

    def smooth(self, deltas: np.ndarray) -> np.ndarray:
        """Smoothed copy of displacements ``(K, n, 3)`` or ``(n, 3)`` (float64)."""
        d = np.asarray(deltas, np.float64)
        single = d.ndim == 2
        d = d[None] if single else d
        out = np.empty_like(d)
        for k in range(d.shape[0]):
            out[k] = self._smooth_one(d[k])
        return out[0] if single else out

    def _active(self, mag: np.ndarray, scale: float) -> np.ndarray:
        active = mag > 1e-4 * scale
        reach = active.astype(np.float32)
        for _ in range(self.levels):
            reach = reach + self._adjacency @ reach
        return reach > 0

    def _smooth_one(self, target: np.ndarray) -> np.ndarray:
        mag = np.linalg.norm(target, axis=1)
        scale = float(mag.max())
        if scale == 0.0 or self.iterations == 0:
            return target.copy()
        active = self._active(mag, scale)
        e = self._edges
        keep = active[e.i] & active[e.j]
        idx = np.flatnonzero(active)
        local = np.full(self.n_vertices, -1, np.int64)
        local[idx] = np.arange(idx.size)
        i, j, g = local[e.i[keep]], local[e.j[keep]], e.g[keep]
        y = target[idx] / scale
        x = y.copy()
        free = self._free[idx]
        lam = self.data_weight
        n = idx.size
        delta = 1e-3
        for _ in range(self.iterations):
            w = g / np.maximum(np.linalg.norm(x[i] - x[j], axis=1), delta)
            wmat = sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                                 shape=(n, n))
            deg = np.asarray(wmat.sum(axis=1)).ravel()
            for _ in range(self.sweeps):
                x_new = (lam * y + wmat @ x) / (lam + deg)[:, None]
                x[free] = x_new[free]
        out = target.copy()
        out[idx] = x * scale
        return out
