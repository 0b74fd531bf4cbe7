"""Roots on the face: depth and normal from the pixel-aligned surface, triangle and barycentric
coordinates on a mesh (section 3.5: "for each root we interpolate the three closest mesh vertices";
Eq. (5.1) carries the barycentric coordinates through the expressions).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from lifelike.types import Mesh, PixelSurface

__all__ = ["SurfaceSampler", "mesh_attachment"]


class SurfaceSampler:
    """Root depth and normal from a :class:`PixelSurface`, snapping roots that fall just off it.

    Beard hairs hang below the jaw where the surface ends: a root off the surface takes the depth
    and normal of the nearest surface pixel when that is within ``max_snap`` pixels.

    Parameters
    ----------
    surface : PixelSurface
    max_snap : float
        Largest snapping distance, photo pixels.
    """

    def __init__(self, surface: PixelSurface, max_snap: float):
        valid = surface.mask & np.isfinite(surface.depth)
        self.surface = surface
        self.max_snap = float(max_snap)
        if not valid.any():
            self._index = None
            return
        ys, xs = np.nonzero(valid)
        pad = int(np.ceil(max_snap)) + 1
        h, w = valid.shape
        self._box = (max(0, xs.min() - pad), max(0, ys.min() - pad), min(w, xs.max() + 1 + pad),
                     min(h, ys.max() + 1 + pad))
        x0, y0, x1, y1 = self._box
        # On a grid of about a megapixel: snapping needs no finer answer, and 24 MP stays cheap.
        self._step = q = max(1, int(np.ceil(np.sqrt((x1 - x0) * (y1 - y0) / 1e6))))
        dist, index = distance_transform_edt(~valid[y0:y1:q, x0:x1:q], return_indices=True)
        self._dist, self._index = dist * q, index * q

    def __call__(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample roots.

        Parameters
        ----------
        xy : (n, 2) float
            Photo coordinates.

        Returns
        -------
        roots : (n, 3) float
            ``(x, y, depth)``.
        normals : (n, 3) float
        ok : (n,) bool
            False where no surface pixel is within ``max_snap``.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        n = xy.shape[0]
        roots = np.zeros((n, 3))
        roots[:, :2] = xy
        normals = np.zeros((n, 3))
        normals[:, 2] = -1.0
        if self._index is None or n == 0:
            return roots, normals, np.zeros(n, bool)
        x0, y0, x1, y1 = self._box
        q = self._step
        px = np.round(xy).astype(int)
        c = np.clip((px[:, 0] - x0 + q // 2) // q, 0, self._dist.shape[1] - 1)
        r = np.clip((px[:, 1] - y0 + q // 2) // q, 0, self._dist.shape[0] - 1)
        inside = (xy[:, 0] >= x0 - 0.5) & (xy[:, 0] < x1 - 0.5) & (xy[:, 1] >= y0 - 0.5) & (xy[:, 1] < y1 - 0.5)
        ok = inside & (self._dist[r, c] <= self.max_snap)
        rr = self._index[0][r, c] + y0
        cc = self._index[1][r, c] + x0
        # A root on the surface keeps its own pixel.
        h, w = self.surface.mask.shape
        on = inside & (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        on[on] = self.surface.mask[px[on, 1], px[on, 0]] & np.isfinite(self.surface.depth[px[on, 1], px[on, 0]])
        rr, cc = np.where(on, px[:, 1], rr), np.where(on, px[:, 0], cc)
        ok |= on
        roots[:, 2] = np.where(ok, self.surface.depth[rr, cc], 0.0)
        normals = np.where(ok[:, None], self.surface.normals[rr, cc], normals)
        return roots, normals, ok


def mesh_attachment(mesh: Mesh, roots: np.ndarray, *, candidates: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Triangle under each root (in image x, y) and its barycentric coordinates.

    The nearest vertices' triangles are tested; a root outside all of them takes the candidate
    whose barycentric coordinates are least negative, clipped to the triangle.

    Parameters
    ----------
    mesh : Mesh
    roots : (n, 3) float
    candidates : int
        Nearest vertices whose triangles are tried.

    Returns
    -------
    triangle : (n,) int64
    barycentric : (n, 3) float64
        Non-negative, summing to 1.
    """
    roots = np.asarray(roots, float)
    n = roots.shape[0]
    if n == 0 or mesh.n_triangles == 0:
        return np.full(n, -1, np.int64), np.zeros((n, 3))
    v2 = mesh.vertices[:, :2]
    tri = mesh.triangles
    order = np.argsort(tri.ravel(), kind="stable")
    owner = order // 3
    start = np.searchsorted(tri.ravel()[order], np.arange(mesh.n_vertices + 1))
    k = min(candidates, mesh.n_vertices)
    _, near = cKDTree(v2).query(roots[:, :2], k=k)
    near = np.asarray(near).reshape(n, k)
    best_t = np.full(n, -1, np.int64)
    best_b = np.zeros((n, 3))
    best_s = np.full(n, -np.inf)
    for j in range(k):
        v = near[:, j]
        counts = start[v + 1] - start[v]
        for slot in range(int(counts.max(initial=0))):
            has = counts > slot
            t = np.full(n, -1, np.int64)
            t[has] = owner[start[v[has]] + slot]
            a, b, c = (v2[tri[np.maximum(t, 0), i]] for i in range(3))
            m = np.stack([b - a, c - a], axis=2)
            det = np.linalg.det(m)
            good = has & (np.abs(det) > 1e-12)
            uv = np.zeros((n, 2))
            uv[good] = np.linalg.solve(m[good], (roots[good, :2] - a[good])[:, :, None])[:, :, 0]
            bary = np.stack([1 - uv.sum(axis=1), uv[:, 0], uv[:, 1]], axis=1)
            score = np.where(good, bary.min(axis=1), -np.inf)
            take = score > best_s
            best_s[take], best_t[take], best_b[take] = score[take], t[take], bary[take]
    best_b = np.clip(best_b, 0.0, None)
    best_b /= np.maximum(best_b.sum(axis=1, keepdims=True), 1e-12)
    return best_t, best_b
