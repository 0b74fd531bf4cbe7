"""Landmark super-triangles ``T(L)`` and the point-subregion classification (section 4.5.1).

The thesis splits the face into 101 triangles over its 68 landmarks but does not list them. Ours:
the 68 iBUG landmarks plus 27 *virtual* points computed from them the same way on every face
(10 forehead points above the brows and 17 points outside the jaw line), Delaunay-triangulated once
on a canonical layout (:data:`SUPER_TRIANGLES`, drawn by :func:`lifelike.rig.sheet.draw_regions`).
Vertices are classified in the frontal plane of the face with the inside-outside test of Eq. (4.2);
the ones left outside every triangle are labelled by the iterative K-nearest-neighbour rule (a vertex
is labelled only once at least ``K`` of its direct neighbours are).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from lifelike.errors import TemplateError

__all__ = [
    "FaceFrame",
    "face_frame",
    "region_points",
    "SUPER_TRIANGLES",
    "inside_outside",
    "classify_vertices",
    "knn_repair",
    "N_REGION_POINTS",
    "lip_sides",
]

_RIGHT_EYE = np.arange(36, 42)
_LEFT_EYE = np.arange(42, 48)
_BROWS = np.arange(17, 27)
_JAW = np.arange(0, 17)
_MOUTH = np.arange(48, 68)
_NOSE_TIP = 30
_CHIN = 8
#: 68 landmarks + 10 forehead points + 17 points outside the jaw line.
N_REGION_POINTS = 95
_FOREHEAD_RISE = 0.55  # of the brow-to-chin distance: about the hairline
_JAW_SPREAD = 0.25  # beyond the jaw, relative to the nose-bridge centre


@dataclass(frozen=True)
class FaceFrame:
    """An orthonormal frame of a face, from its 68 landmarks.

    Attributes
    ----------
    origin : (3,) float64
        Mean of the 68 landmarks.
    axes : (3, 3) float64
        Rows: ``x`` (subject's right eye to left eye), ``up`` (mouth to eyes, orthogonalised),
        ``out`` (out of the face, toward a frontal viewer).
    """

    origin: np.ndarray
    axes: np.ndarray

    def project(self, points: np.ndarray) -> np.ndarray:
        """Frontal-plane coordinates ``(n, 2)`` of points ``(n, 3)`` (Eq. (4.2)'s XY plane)."""
        return (np.asarray(points, np.float64) - self.origin) @ self.axes[:2].T


def face_frame(landmarks68: np.ndarray) -> FaceFrame:
    """The :class:`FaceFrame` of 68 3D landmarks ``(68, 3)`` (any units, any handedness of axes)."""
    lm = np.asarray(landmarks68, np.float64)
    if lm.shape != (68, 3) or not np.all(np.isfinite(lm)):
        raise TemplateError(f"expected 68 finite 3D landmarks, got shape {lm.shape}; re-detect them")
    x = lm[_LEFT_EYE].mean(0) - lm[_RIGHT_EYE].mean(0)
    x /= np.linalg.norm(x)
    up = 0.5 * (lm[_LEFT_EYE].mean(0) + lm[_RIGHT_EYE].mean(0)) - lm[_MOUTH].mean(0)
    up -= x * (up @ x)
    up /= np.linalg.norm(up)
    out = np.cross(x, up)
    if (lm[_NOSE_TIP] - lm.mean(0)) @ out < 0:
        # A mirrored layout (y down, z away): keep x and up, the nose decides what "out" is.
        out = -out
    return FaceFrame(origin=lm.mean(0), axes=np.stack([x, up, out]))


def region_points(landmarks2d: np.ndarray) -> np.ndarray:
    """The 95 super-triangle corners ``(95, 2)`` from 68 frontal-plane landmarks ``(68, 2)``.

    Forehead points: the brow points raised by ``0.55`` of the brow-to-chin distance. Outer points:
    the jaw points pushed ``25 %`` further from the nose-bridge centre. Both follow the face, so the
    same rule gives corresponding points on any two faces.
    """
    lm = np.asarray(landmarks2d, np.float64)
    up = lm[_BROWS].mean(0) - lm[_CHIN]
    forehead = lm[_BROWS] + _FOREHEAD_RISE * up
    centre = lm[27:31].mean(0)
    outer = centre + (1 + _JAW_SPREAD) * (lm[_JAW] - centre)
    return np.concatenate([lm, forehead, outer])


def _canonical_super_triangles() -> np.ndarray:
    """Delaunay triangles of the canonical layout (kept as a literal: see SUPER_TRIANGLES)."""
    from scipy.spatial import Delaunay

    return Delaunay(region_points(_CANONICAL_68)).simplices


# A frontal 68-landmark layout (x right, y up, interocular distance 6.5), measured on the ICT-FaceKit
# generic neutral face with the inner lips parted slightly; only used to fix the triangulation below.
_CANONICAL_68 = np.array(
    [
     [-7.30, 5.30], [-7.30, 3.10], [-6.90, 1.10], [-6.50, -0.90], [-5.70, -3.20], [-4.30, -5.20],
     [-3.00, -6.20], [-1.50, -7.00], [0.00, -7.30], [1.50, -7.00], [3.00, -6.20], [4.30, -5.20],
     [5.70, -3.20], [6.50, -0.90], [6.90, 1.10], [7.30, 3.10], [7.30, 5.30], [-5.80, 5.70],
     [-4.90, 6.10], [-3.80, 6.20], [-2.40, 5.90], [-1.20, 5.60], [1.20, 5.60], [2.40, 5.90],
     [3.80, 6.20], [4.90, 6.10], [5.80, 5.70], [0.00, 3.50], [0.00, 2.20], [0.00, 1.10],
     [0.00, -0.30], [-1.30, -1.20], [-0.60, -1.40], [0.00, -1.50], [0.60, -1.40], [1.30, -1.20],
     [-4.50, 3.80], [-3.90, 4.00], [-2.80, 4.00], [-1.80, 3.40], [-2.70, 3.20], [-3.80, 3.30],
     [1.80, 3.40], [2.80, 4.00], [3.90, 4.00], [4.50, 3.80], [3.80, 3.30], [2.70, 3.20],
     [-2.50, -3.30], [-1.70, -2.90], [-0.70, -2.70], [0.00, -2.80], [0.70, -2.70], [1.70, -2.90],
     [2.50, -3.30], [1.80, -4.00], [1.00, -4.40], [0.00, -4.50], [-1.00, -4.40], [-1.80, -4.00],
     [-2.20, -3.30], [-1.00, -3.20], [0.00, -3.15], [1.00, -3.20], [2.20, -3.30], [1.10, -3.60],
     [0.00, -3.65], [-1.10, -3.60],
    ]
)

#: ``(T, 3)`` int: our super-triangles ``T(L)`` as indices into :func:`region_points`.
SUPER_TRIANGLES = _canonical_super_triangles()


def inside_outside(points2d: np.ndarray, corners2d: np.ndarray, triangles: np.ndarray,
                   tolerance: float = 0.0) -> np.ndarray:
    """Eq. (4.2): which super-triangle contains each point, ``-1`` for none.

    For triangle ``j`` with corners ``t^0, t^1, t^2`` and normal ``N`` (the sign of its own area,
    so a mirrored layout works too), ``mu(v, t^n) = 1`` if ``N ((t^{n+1} - t^n) x (v - t^n)) >= 0``;
    the point is inside when the three ``mu`` sum to 3. The first containing triangle wins.

    Parameters
    ----------
    points2d : (n, 2) float
    corners2d : (c, 2) float
    triangles : (T, 3) int
    tolerance : float
        Slack on each edge test, in the units of the points (ties on shared edges).

    Returns
    -------
    (n,) int64
    """
    p = np.asarray(points2d, np.float64)
    t = corners2d[triangles]  # (T, 3, 2)
    e = np.roll(t, -1, axis=1) - t  # t^{n+1} - t^n
    area = e[:, 0, 0] * e[:, 1, 1] - e[:, 0, 1] * e[:, 1, 0]
    sign = np.where(area >= 0, 1.0, -1.0)
    length = np.maximum(np.linalg.norm(e, axis=2), 1e-300)
    out = np.full(len(p), -1, np.int64)
    for start in range(0, len(p), 8192):
        q = p[start:start + 8192, None, None, :] - t[None]  # (b, T, 3, 2)
        cross = (e[None, ..., 0] * q[..., 1] - e[None, ..., 1] * q[..., 0]) * sign[None, :, None]
        mu = cross >= -tolerance * length[None]
        inside = mu.sum(axis=2) == 3
        hit = inside.any(axis=1)
        out[start:start + 8192][hit] = inside[hit].argmax(axis=1)
    return out


def knn_repair(labels: np.ndarray, adjacency: sp.csr_matrix, k: int = 2,
               points: np.ndarray | None = None, max_iterations: int = 10_000) -> np.ndarray:
    """Label the unassigned vertices (``-1``) by the iterative K-nearest-neighbour rule (4.5.1).

    Each pass labels an unassigned vertex with the most common label among its direct neighbours,
    but only if at least ``min(k, degree)`` of them are labelled, so the triangular shape of the
    regions grows outward instead of being guessed. Vertices no pass can reach (components without
    any labelled vertex) take the label of the nearest labelled point when ``points`` is given.

    Returns
    -------
    (n,) int64, a copy of ``labels`` with the repaired entries.
    """
    lab = np.asarray(labels, np.int64).copy()
    adj = adjacency.tocsr()
    degree = np.diff(adj.indptr)
    n_labels = int(lab.max()) + 1 if np.any(lab >= 0) else 0
    if n_labels == 0:
        raise TemplateError("no vertex lies inside the landmark regions; the landmarks do not fit this mesh")
    for _ in range(max_iterations):
        todo = np.flatnonzero(lab < 0)
        if todo.size == 0:
            break
        sub = adj[todo]
        rows = np.repeat(np.arange(todo.size), np.diff(sub.indptr))
        nb = lab[sub.indices]
        ok = nb >= 0
        counts = sp.csr_matrix((np.ones(ok.sum()), (rows[ok], nb[ok])), shape=(todo.size, n_labels))
        n_lab = np.asarray(counts.sum(axis=1)).ravel()
        ready = n_lab >= np.minimum(k, np.maximum(degree[todo], 1))
        ready &= n_lab > 0
        if not ready.any():
            break
        best = np.asarray(counts[np.flatnonzero(ready)].argmax(axis=1)).ravel()
        lab[todo[ready]] = best
    left = lab < 0
    if left.any() and points is not None:
        tree = cKDTree(points[~left])
        _, idx = tree.query(points[left])
        lab[left] = lab[~left][idx]
    return lab


def classify_vertices(vertices: np.ndarray, adjacency: sp.csr_matrix, landmarks68: np.ndarray,
                      frame: FaceFrame | None = None, k: int = 2) -> np.ndarray:
    """Super-triangle label of every vertex: Eq. (4.2), then :func:`knn_repair`.

    Parameters
    ----------
    vertices : (n, 3) float
    adjacency : (n, n) sparse
        Vertex adjacency of the mesh.
    landmarks68 : (68, 3) float
        The mesh's landmarks, in the same space as ``vertices``.
    frame : FaceFrame, optional
        Frontal frame to project in (default: the landmarks' own).

    Returns
    -------
    (n,) int64 in ``[0, len(SUPER_TRIANGLES))``.
    """
    frame = face_frame(landmarks68) if frame is None else frame
    corners = region_points(frame.project(landmarks68))
    labels = _label_image_lookup(frame.project(vertices), corners, SUPER_TRIANGLES)
    return knn_repair(labels, adjacency, k=k, points=np.asarray(vertices, np.float64))


def _label_image_lookup(points2d: np.ndarray, corners2d: np.ndarray, triangles: np.ndarray,
                        size: int = 1024) -> np.ndarray:
    """Eq. (4.2) for many points at once: rasterise the super-triangles into a label image.

    Same answer as :func:`inside_outside` except within half a pixel (1/1024 of the layout) of a
    super-triangle edge, where either neighbour is as good; O(n) instead of O(n T).
    """
    from lifelike.render.raster import rasterize

    lo = corners2d.min(axis=0)
    scale = (size - 1) / max(float((corners2d.max(axis=0) - lo).max()), 1e-300)
    screen = np.column_stack([(corners2d - lo) * scale, np.zeros(len(corners2d))])
    frags = rasterize(screen, triangles, size, size)
    pix = np.rint((np.asarray(points2d, np.float64) - lo) * scale).astype(np.int64)
    ok = (pix >= 0).all(axis=1) & (pix < size).all(axis=1)
    out = np.full(len(pix), -1, np.int64)
    out[ok] = frags.triangle[pix[ok, 1], pix[ok, 0]]
    return out


def lip_sides(vertices: np.ndarray, triangles: np.ndarray, landmarks68: np.ndarray, *, band: float = 0.02,
              reach: float = 0.12) -> np.ndarray:
    """Which lip each vertex near the mouth belongs to: ``+1`` upper, ``-1`` lower, ``0`` neither.

    The super-triangles meet at the inner-lip landmarks, whose straight segments only approximate
    the curved contact line of a closed mouth, so vertices within a millimetre or two of it were
    matched to the *other* lip (ICT's inner upper lip onto the target's lower lip): a lip-rolling
    shape then moved the wrong lip there. Here the side is topological: vertices over the mouth's
    width farther than ``band`` face sizes above (below) the mouth line (the mean of the upper and
    lower inner-lip landmarks, frontal plane) seed the upper (lower) lip, and the vertices within
    the band take the side of the geodesically nearer seeds (Dijkstra over the mesh edges within
    ``reach``; a lip-cut mesh joins the lips only at the corners, so this follows the cut).

    Parameters
    ----------
    vertices : (n, 3) float
    triangles : (m, 3) int
    landmarks68 : (68, 3) float
        In the space of ``vertices``.
    band, reach : float
        Half-widths (face sizes) of the ambiguous band and of the labelled zone around the mouth line.

    Returns
    -------
    (n,) int8
    """
    v = np.asarray(vertices, np.float64)
    lm = np.asarray(landmarks68, np.float64)
    frame = face_frame(lm)
    p, q = frame.project(v), frame.project(lm)
    size = float(np.linalg.norm(lm.max(axis=0) - lm.min(axis=0)))
    line = np.stack([q[60], 0.5 * (q[61] + q[67]), 0.5 * (q[62] + q[66]), 0.5 * (q[63] + q[65]), q[64]])
    line = line[np.argsort(line[:, 0])]
    dy = p[:, 1] - np.interp(p[:, 0], line[:, 0], line[:, 1])  # frontal "up" is +y
    near = (p[:, 0] > line[0, 0]) & (p[:, 0] < line[-1, 0]) & (np.abs(dy) < reach * size)
    side = np.zeros(len(v), np.int8)
    side[near & (dy > band * size)] = 1
    side[near & (dy < -band * size)] = -1
    ambiguous = np.flatnonzero(near & (side == 0))
    if ambiguous.size == 0 or not (side == 1).any() or not (side == -1).any():
        return side
    sub = np.flatnonzero(near)
    local = np.full(len(v), -1, np.int64)
    local[sub] = np.arange(sub.size)
    t = np.asarray(triangles, np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    e = e[(local[e[:, 0]] >= 0) & (local[e[:, 1]] >= 0)]
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1) + 1e-12 * size
    graph = sp.csr_matrix((w, (local[e[:, 0]], local[e[:, 1]])), shape=(sub.size, sub.size))
    up = dijkstra(graph, directed=False, indices=local[side == 1], min_only=True)[local[ambiguous]]
    down = dijkstra(graph, directed=False, indices=local[side == -1], min_only=True)[local[ambiguous]]
    reached = np.isfinite(up) | np.isfinite(down)
    side[ambiguous[reached]] = np.where(up[reached] < down[reached], 1, -1)
    return side
