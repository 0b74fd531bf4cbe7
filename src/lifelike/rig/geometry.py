"""Small mesh-geometry helpers shared by the rig stage (section 4.5).

Similarity Procrustes (the alignment step of Algorithm 3), exact closest points on triangles (the
"projection subject to the condition that the projection lies in the triangle" of section 4.5.2),
vertex adjacency and geodesic rings (the neighbourhoods ``N_l`` of Eq. (4.8)), and the triangle-flip
count the benchmarks report.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from lifelike.errors import MeshInputError

__all__ = [
    "similarity_procrustes",
    "closest_point_on_triangles",
    "vertex_adjacency",
    "ring_edges",
    "face_normals",
    "triangle_flips",
    "validate_mesh_arrays",
]


def validate_mesh_arrays(vertices: np.ndarray, triangles: np.ndarray, what: str = "mesh") -> None:
    """Raise :class:`MeshInputError` unless ``vertices (n, 3)`` / ``triangles (m, 3)`` are usable.

    Checks finite coordinates, indices in range and at least one non-degenerate triangle.
    """
    v = np.asarray(vertices)
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
        raise MeshInputError(f"{what}: vertices must be an (n, 3) array with n >= 3, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise MeshInputError(f"{what}: vertices contain NaN or infinite values; repair the mesh")
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
        raise MeshInputError(f"{what}: triangles must be an (m, 3) array with m >= 1, got {t.shape}")
    if t.min() < 0 or t.max() >= v.shape[0]:
        raise MeshInputError(f"{what}: triangle indices out of range [0, {v.shape[0]})")
    area2 = np.linalg.norm(face_normals(v, t, unit=False), axis=1)
    if not np.any(area2 > 0):
        raise MeshInputError(f"{what}: every triangle is degenerate (zero area)")


def similarity_procrustes(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None):
    """Least-squares similarity ``target ~ s R source + t`` (Umeyama), a proper rotation.

    Parameters
    ----------
    source, target : (k, 3) float
        Corresponding points (the 68 landmarks of both faces).
    weights : (k,) float, optional
        Non-negative weight per pair.

    Returns
    -------
    s : float
    R : (3, 3) float64, ``det R = +1``
    t : (3,) float64
    """
    a = np.asarray(source, np.float64)
    b = np.asarray(target, np.float64)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    ma, mb = w @ a, w @ b
    a0, b0 = a - ma, b - mb
    cov = (b0 * w[:, None]).T @ a0
    u, sig, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    fix = np.array([1.0, 1.0, d])
    rot = (u * fix) @ vt
    var = float(w @ (a0**2).sum(axis=1))
    s = float((sig * fix).sum() / var)
    return s, rot, mb - s * rot @ ma


def closest_point_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Exact closest point of each ``p[i]`` on triangle ``(a[i], b[i], c[i])`` (Ericson, 5.1.5).

    Parameters
    ----------
    p, a, b, c : (n, 3) float64

    Returns
    -------
    bary : (n, 3) float64
        Barycentric coordinates of the closest point (non-negative, summing to 1).
    dist2 : (n,) float64
        Squared distance from ``p`` to it.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 1 / 3)
        w = np.where(denom != 0, vc / denom, 1 / 3)
        bary = np.stack([1 - v - w, v, w], axis=1)
        # Edge and vertex regions, from the most general case to the most specific one.
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = np.clip(d1 / (d1 - d3), 0, 1)
        bary[e_ab] = np.stack([1 - t, t, 0 * t], axis=1)[e_ab]
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = np.clip(d2 / (d2 - d6), 0, 1)
        bary[e_ac] = np.stack([1 - t, 0 * t, t], axis=1)[e_ac]
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = np.clip((d4 - d3) / ((d4 - d3) + (d5 - d6)), 0, 1)
        bary[e_bc] = np.stack([0 * t, 1 - t, t], axis=1)[e_bc]
    one = np.eye(3)
    bary[(d1 <= 0) & (d2 <= 0)] = one[0]
    bary[(d3 >= 0) & (d4 <= d3)] = one[1]
    bary[(d6 >= 0) & (d5 <= d6)] = one[2]
    bary = np.nan_to_num(bary, nan=1 / 3)
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return bary, ((q - p) ** 2).sum(axis=1)


def vertex_adjacency(triangles: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency ``(n, n)`` CSR matrix of a triangle mesh (no self loops)."""
    t = np.asarray(triangles, np.int64)
    i = np.concatenate([t[:, 0], t[:, 1], t[:, 2], t[:, 1], t[:, 2], t[:, 0]])
    j = np.concatenate([t[:, 1], t[:, 2], t[:, 0], t[:, 0], t[:, 1], t[:, 2]])
    adj = sp.csr_matrix((np.ones(i.size, np.float32), (i, j)), shape=(n_vertices, n_vertices))
    adj.data[:] = 1.0
    adj.setdiag(0)
    adj.eliminate_zeros()
    return adj


def ring_edges(adjacency: sp.csr_matrix, levels: int) -> list[np.ndarray]:
    """Undirected vertex pairs at geodesic ring distance exactly ``l`` for ``l = 1..levels``.

    The neighbourhoods ``N_l`` of Eq. (4.8): a vertex is a neighbour of another just once, at the
    smallest ring where it appears (``N_l`` and ``N_m`` are disjoint for ``m < l``).

    Returns
    -------
    list of (e_l, 2) int64 arrays with ``i < j``.
    """
    n = adjacency.shape[0]
    a = (adjacency > 0).astype(np.float32).tocsr()
    seen = (a + sp.identity(n, np.float32, format="csr")).tocsr()
    reach = a
    out = []
    for level in range(1, levels + 1):
        if level > 1:
            reach = (reach @ a).tocsr()
            reach.data[:] = 1.0
            new = reach - reach.multiply(seen)
            new.eliminate_zeros()
            seen = (seen + new).tocsr()
            seen.data[:] = 1.0
            ring = new.tocoo()
        else:
            ring = a.tocoo()
        keep = ring.row < ring.col
        out.append(np.stack([ring.row[keep], ring.col[keep]], axis=1).astype(np.int64))
    return out


def face_normals(vertices: np.ndarray, triangles: np.ndarray, unit: bool = True) -> np.ndarray:
    """Triangle normals ``cross(v1 - v0, v2 - v0)``, ``(m, 3)``; unit length if ``unit``."""
    v = np.asarray(vertices, np.float64)
    t = np.asarray(triangles)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    if unit:
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return n


def triangle_flips(rest: np.ndarray, moved: np.ndarray, triangles: np.ndarray) -> int:
    """Number of triangles whose normal turns by more than 90 degrees between two poses."""
    n0 = face_normals(rest, triangles, unit=False)
    n1 = face_normals(moved, triangles, unit=False)
    ok = np.linalg.norm(n0, axis=1) > 0
    return int(np.count_nonzero((np.einsum("ij,ij->i", n0, n1) < 0) & ok))
