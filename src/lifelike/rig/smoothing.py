"""Gaussian-weighted total-variation smoothing of transferred displacements (section 4.6.2, Eq. (4.8)).

We minimise, per blendshape, over the displacements ``d`` (the expression, not the face: the
target's own relief rides on ``v(0)`` untouched, Eq. (4.7))::

    E(d) = lambda/2 sum_i |d_i - d~_i|^2 + sum_{l=1..L} g_l sum_i sum_{j in N_l(i)} |d_i - d_j|

with ``N_l`` the vertices exactly ``l`` rings away (disjoint levels, as in the thesis) and the
Gaussian level weight ``g_l = exp(-(l - 1)^2 / (2 sigma^2))`` (the thesis's ``1 / (omega_l omega_d)``).
The data term, which Eq. (4.8) leaves implicit, keeps the expression from flattening. Landmark
vertices are not smoothed. The minimiser is approximated by iteratively reweighted least squares:
each pass freezes ``w_ij = g_l / max(|d_i - d_j|, delta)`` (normalised per vertex, the thesis's
``omega_d``) and relaxes the quadratic with Jacobi steps, on the vertices the shape actually moves
(plus ``L`` rings), so a local blendshape costs little.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lifelike.rig.folds import incidence as _incidence
from lifelike.rig.geometry import ring_edges, vertex_adjacency

__all__ = ["TVSmoother", "unfold"]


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
        ``lambda``: in a smooth region one pass blends each vertex with its neighbours' weighted
        mean by ``lambda : 1`` (larger keeps more of the transferred shape).
    iterations : int
        IRLS reweightings (each followed by ``sweeps`` Jacobi steps).
    delta : float
        TV threshold, relative to the shape's largest displacement: neighbour differences below it
        are smoothed like a Laplacian, larger ones get the TV weight ``delta / |d_i - d_j|``.
    fixed : (k,) int, optional
        Vertices kept exactly (the landmarks).
    region : (n,) bool, optional
        Only these vertices are smoothed (with ``L`` rings of context): e.g. where the mapping
        tears (:func:`lifelike.rig.transfer.mapping_seams`); elsewhere the transferred field is
        the source's own smooth field and is left as it is.
    """

    def __init__(self, triangles, n_vertices: int, *, levels: int = 2, sigma: float = 1.0,
                 data_weight: float = 1.0, iterations: int = 2, sweeps: int = 1, delta: float = 0.05,
                 fixed=None, region=None):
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
        self.delta = float(delta)
        self._free = np.ones(n_vertices, bool)
        if fixed is not None:
            self._free[np.asarray(fixed, np.int64)] = False
        self._local = None
        if region is not None:
            # One active set for every shape: localise its edges once.
            grown = self._dilate(np.asarray(region, bool))
            self._free &= np.asarray(region, bool)
            self._local = self._localise(grown)

    @property
    def adjacency(self):
        """The target's ``(n, n)`` 0/1 vertex adjacency."""
        return self._adjacency

    def _localise(self, active: np.ndarray):
        e = self._edges
        keep = active[e.i] & active[e.j]
        idx = np.flatnonzero(active)
        local = np.full(self.n_vertices, -1, np.int64)
        local[idx] = np.arange(idx.size)
        i, j, g = local[e.i[keep]], local[e.j[keep]], e.g[keep]
        # omega_d: normalise each vertex's Gaussian ring weights to sum 1, so that in a smooth
        # region one pass blends the vertex with its weighted neighbour mean by lambda : 1.
        norm = np.bincount(i, g, idx.size) + np.bincount(j, g, idx.size)
        gi, gj = g / np.maximum(norm[i], 1e-300), g / np.maximum(norm[j], 1e-300)
        return idx, i, j, gi, gj, self._free[idx]

    def smooth(self, deltas: np.ndarray) -> np.ndarray:
        """Smoothed copy of displacements ``(K, n, 3)`` or ``(n, 3)`` (float64)."""
        d = np.array(deltas, np.float64)
        for k in range(d.shape[0] if d.ndim == 3 else 0):
            self.smooth_inplace(d[k])
        if d.ndim == 2:
            self.smooth_inplace(d)
        return d

    def smooth_inplace(self, delta: np.ndarray) -> None:
        """Smooth one shape's displacements ``(n, 3) float64`` in place."""
        self._smooth_one(delta)

    def _dilate(self, mask: np.ndarray) -> np.ndarray:
        for _ in range(self.levels):
            mask = mask | (self._adjacency @ mask.astype(np.float32) > 0)
        return mask

    def _smooth_one(self, target: np.ndarray) -> np.ndarray:
        """Smooth ``target (n, 3)`` in place and return it."""
        if self.iterations == 0:
            return target
        if self._local is not None:
            idx, i, j, gi, gj, free = self._local
            # Only where this shape moves: a local shape (a blink) touches few seam vertices.
            mag = np.abs(target[idx]).max(axis=1)
            moving = mag > 1e-3 * float(mag.max()) if mag.size and mag.max() > 0 else np.zeros(idx.size, bool)
            if not moving.all():
                keep = moving[i] | moving[j]
                touched = np.zeros(idx.size, bool)
                touched[i[keep]] = touched[j[keep]] = True
                sub = np.flatnonzero(touched)
                local = np.full(idx.size, -1, np.int64)
                local[sub] = np.arange(sub.size)
                idx, i, j, gi, gj, free = idx[sub], local[i[keep]], local[j[keep]], gi[keep], gj[keep], free[sub] & moving[sub]
        else:
            mag = np.linalg.norm(target, axis=1)
            idx, i, j, gi, gj, free = self._localise(self._dilate(mag > 1e-3 * float(mag.max())))
        out = target
        if idx.size == 0:
            return out
        y = target[idx]
        scale = float(np.sqrt((y**2).sum(axis=1).max()))
        if scale == 0.0:
            return out
        y = y / scale
        x = y.copy()
        m, lam = idx.size, self.data_weight
        for _ in range(self.iterations):
            # TV reweighting (Huber-capped at delta): large jumps get small weights and survive.
            tv = self.delta / np.maximum(np.linalg.norm(x[i] - x[j], axis=1), self.delta)
            wi, wj = gi * tv, gj * tv
            den = np.bincount(i, wi, m) + np.bincount(j, wj, m)
            for _ in range(self.sweeps):
                num = np.stack([np.bincount(i, wi * x[j, c], m) + np.bincount(j, wj * x[i, c], m)
                                for c in range(3)], axis=1)
                x_new = (lam * y + num) / (lam + den)[:, None]
                x[free] = x_new[free]
        out[idx[free]] = x[free] * scale  # the rest keeps its exact input values
        return out


def unfold(rest: np.ndarray, deltas: np.ndarray, triangles: np.ndarray, adjacency, *, rounds: int = 8,
           rings: int = 2, allowed: np.ndarray | None = None, rest_normals: np.ndarray | None = None,
           incidence=None, watch: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Remove folded triangles from transferred displacements by local Laplacian relaxation.

    Where ``rest + d`` turns a triangle over (its normal flips), the displacements of its vertices
    and ``rings`` rings around them are replaced by their neighbours' mean, again and again until
    no triangle is folded or ``rounds`` is reached. A constant displacement folds nothing, so this
    converges; it touches only the folds' surroundings, and after the first pass only the
    triangles around what it changed are tested again.

    Parameters
    ----------
    rest : (n, 3) float
    deltas : (n, 3) float
    triangles : (m, 3) int
    adjacency : (n, n) sparse 0/1
    allowed : (m,) bool, optional
        Triangles that may fold (the source folds there too: a lip rolling over, an eyelid
        closing); they are neither counted nor relaxed.
    rest_normals : (m, 3) float, optional
        ``cross(v1 - v0, v2 - v0)`` of the rest triangles (precomputed by the caller).
    incidence : (n, m) sparse 0/1, optional
        Vertex-triangle incidence (precomputed by the caller).
    watch : (w,) int, optional
        The only triangles to test (default: all that move); ``allowed`` is then ``(w,)`` too.

    Returns
    -------
    deltas : (n, 3) float64, a corrected copy
    folds : int
        Triangles still folded at the end.
    """
    d = np.asarray(deltas, np.float64)
    d = d.copy() if d is deltas or not d.flags.writeable else d
    t = np.asarray(triangles)
    n0 = _tri_normals(rest, t) if rest_normals is None else rest_normals
    if incidence is None:
        incidence = _incidence(t, len(rest))
    deg = np.maximum(np.diff(adjacency.indptr), 1)
    may_fold = np.zeros(len(t), bool)
    if watch is None:
        candidates = np.flatnonzero((np.abs(d).max(axis=1) > 0)[t].any(axis=1))
        may_fold[candidates] = True
        if allowed is not None:
            may_fold &= ~np.asarray(allowed, bool)
    else:
        watch = np.asarray(watch, np.int64)
        ok = np.abs(d[t[watch]]).reshape(len(watch), 9).max(axis=1) > 0 if len(watch) else np.zeros(0, bool)
        if allowed is not None:
            ok &= ~np.asarray(allowed, bool)
        may_fold[watch[ok]] = True
    candidates = np.flatnonzero(may_fold)
    folds = 0
    for _ in range(rounds + 1):
        tc = t[candidates]
        p = rest[tc] + d[tc]  # (c, 3, 3): only the watched corners
        n1 = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        bad = candidates[np.einsum("ij,ij->i", n0[candidates], n1) < 0]
        folds = int(bad.size)
        if folds == 0 or _ == rounds:
            break
        idx = np.unique(t[bad].ravel())
        for _ in range(rings):  # grow by rings, touching only the rows of the region
            idx = np.union1d(idx, adjacency[idx].indices)
        d[idx] = (adjacency[idx] @ d) / deg[idx, None]
        near = np.unique(incidence[idx].indices)
        candidates = near[may_fold[near]]
    return d, folds


def _tri_normals(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    a = v[t[:, 0]]
    return np.cross(v[t[:, 1]] - a, v[t[:, 2]] - a)
