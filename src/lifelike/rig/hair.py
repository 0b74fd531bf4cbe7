"""Hair that follows the expressions (thesis section 5.5, Eq. (5.1)).

Each strand root keeps its barycentric coordinates on its mesh triangle. Under a blendshape the
root moves with the triangle (``Delta p``) and the whole strand turns with the triangle's tangent
frame (``Delta n``): ``F(p + Delta p, n + Delta n, l, w, r, theta, g)``. The strand's own shape
parameters are unchanged, so the strand is carried rigidly by its root triangle:

    q' = p' + R (q - p),   p = sum_i beta_i v_i,   R = F(v') F(v)^T

with ``F = [e1, e2, n]`` the orthonormal frame of the triangle (first edge, in-plane
perpendicular, normal). This gives each blendshape a morph target for the hair primitive with
the same name as the skin's, so a slider moves skin and beard together in any glTF viewer.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from lifelike.types import Mesh, Strands

__all__ = ["strand_morph_targets", "triangle_frames", "attach_roots"]


def triangle_frames(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Orthonormal frames ``(m, 3, 3)`` of triangles: columns first edge, in-plane normal, normal."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    e1 = b - a
    normal = np.cross(e1, c - a)
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    e2 = np.cross(normal, e1)
    return np.stack([e1, e2, normal], axis=2)


def attach_roots(mesh: Mesh, roots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest triangle and clamped barycentric coordinates of each root point.

    Parameters
    ----------
    mesh : Mesh
    roots : (s, 3) float

    Returns
    -------
    triangle : (s,) int64
    barycentric : (s, 3) float64
    """
    centroids = mesh.vertices[mesh.triangles].mean(axis=1)
    _, candidates = cKDTree(centroids).query(roots, k=min(8, len(centroids)))
    candidates = np.atleast_2d(candidates)
    best_t = np.zeros(len(roots), np.int64)
    best_b = np.zeros((len(roots), 3))
    best_d = np.full(len(roots), np.inf)
    for column in candidates.T:
        bary = _closest_barycentric(mesh.vertices[mesh.triangles[column]], roots)
        points = np.einsum("sk,skd->sd", bary, mesh.vertices[mesh.triangles[column]])
        dist = np.linalg.norm(points - roots, axis=1)
        better = dist < best_d
        best_d[better], best_t[better], best_b[better] = dist[better], column[better], bary[better]
    return best_t, best_b


def _closest_barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of the projection of ``p`` on each triangle, clamped inside."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    denom = np.where(np.abs(d00 * d11 - d01 ** 2) > 1e-300, d00 * d11 - d01 ** 2, 1e-300)
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    bary = np.clip(np.column_stack([1 - v - w, v, w]), 0, None)
    return bary / np.maximum(bary.sum(axis=1, keepdims=True), 1e-300)


def strand_morph_targets(mesh: Mesh, strands: Strands, deltas: np.ndarray) -> np.ndarray:
    """Per-blendshape offsets of every strand point, Eq. (5.1).

    Parameters
    ----------
    mesh : Mesh
        The rest mesh the strands are rooted on.
    strands : Strands
        With ``root_triangle`` / ``root_barycentric`` on ``mesh`` (roots with ``root_triangle``
        -1 or missing are attached to their nearest triangle here).
    deltas : (k, n, 3) float
        The mesh's blendshape offsets.

    Returns
    -------
    (k, P, 3) float64
        Offsets of the strand points, in the same space as ``deltas``.
    """
    deltas = np.asarray(deltas, np.float64)
    starts = np.concatenate([[0], np.cumsum(strands.counts)[:-1]]).astype(np.int64)
    roots = strands.points[starts]
    triangle = np.asarray(strands.root_triangle, np.int64)
    bary = np.asarray(strands.root_barycentric, np.float64)
    if len(triangle) != strands.n_strands or (triangle < 0).any():
        attached_t, attached_b = attach_roots(mesh, roots)
        if len(triangle) != strands.n_strands:
            triangle, bary = attached_t, attached_b
        else:
            missing = triangle < 0
            triangle, bary = triangle.copy(), bary.copy()
            triangle[missing], bary[missing] = attached_t[missing], attached_b[missing]
    corners = mesh.triangles[triangle]  # (s, 3)
    strand_of_point = np.repeat(np.arange(strands.n_strands), strands.counts)
    rest_root = np.einsum("sk,skd->sd", bary, mesh.vertices[corners])
    relative = strands.points - rest_root[strand_of_point]
    rest_frames = triangle_frames(mesh.vertices, corners)  # (s, 3, 3)
    out = np.empty((len(deltas), len(strands.points), 3))
    for k, delta in enumerate(deltas):
        moved = mesh.vertices[corners] + delta[corners]  # (s, 3, 3) corner positions
        moved_frames = triangle_frames(moved.reshape(-1, 3), np.arange(3 * len(corners)).reshape(-1, 3))
        rotation = moved_frames @ np.transpose(rest_frames, (0, 2, 1))  # R = F' F^T
        root_shift = np.einsum("sk,skd->sd", bary, delta[corners])
        turned = np.einsum("pij,pj->pi", rotation[strand_of_point], relative)
        out[k] = root_shift[strand_of_point] + turned - relative
    return out
