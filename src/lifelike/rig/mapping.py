"""The source-to-target mapping ``M`` and its inverse (section 4.5.2, Eqs. (4.3)-(4.6)), built once.

For every target vertex ``v_t^i`` we find the source element ``c_S^k`` it projects onto and its
barycentric coordinates there; the source displacement at that point is the barycentric mix of the
element's vertex displacements (Fig. 4.4), and the inverse mapping carries it into the target's frame.
All of it is linear in the source displacements, so the whole mapping is one sparse
``(3 n_t, 3 n_s)`` matrix and transferring a blendshape is one matrix product.

How we do each step (choices measured in ``benchmarks/expressions.py``, see docs/design/rig.md, "Mapping"):

* Alignment: similarity Procrustes of the 68 landmarks (Algorithm 3, "mesh aligning").
* The super-triangles' deformation ``epsilon(T) = T_target T_source^-1`` of Eq. (4.5) is realised
  as a smooth field: a thin-plate-spline warp through the landmark pairs takes the target onto the
  aligned source (so that it lands on the right super-triangle and source element), and its
  Jacobian ``J`` is the local change of scale and orientation between the two faces, continuous
  across super-triangle borders. ``frame_correction`` blends ``J^-1`` with the identity.
* The projection of Eq. (4.5) onto the elements of the same super-triangle: exact closest points on
  the source triangles whose regions (Eq. (4.2) + KNN repair) include the target vertex's region.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import RBFInterpolator
from scipy.spatial import cKDTree

from lifelike.errors import TemplateError
from lifelike.rig.geometry import closest_point_on_triangles, similarity_procrustes, validate_mesh_arrays, vertex_adjacency
from lifelike.rig.regions import classify_vertices, face_frame, lip_sides

__all__ = ["ElementMatching", "ExpressionMapping", "build_mapping", "warp_points"]

logger = logging.getLogger(__name__)

_CANDIDATES = 12  # nearest source triangles (by centroid) tested exactly per target vertex
_CHUNK = 32768


def _face_size(landmarks: np.ndarray) -> float:
    span = landmarks.max(axis=0) - landmarks.min(axis=0)
    return float(np.linalg.norm(span))


@dataclass(frozen=True)
class ExpressionMapping:
    """A built source -> target mapping; apply it to any number of blendshapes.

    Attributes
    ----------
    matrix : (3 n_t, 3 n_s) scipy.sparse.csr_matrix
        ``vec(d_t) = matrix @ vec(d_s)`` (row-major ``(n, 3)`` flattening): Eqs. (4.5)-(4.6).
    source_triangle : (n_t,) int64
        Source element ``c_S^k`` each target vertex projects onto.
    barycentric : (n_t, 3) float64
        Its barycentric coordinates there (``lambda_t^i``).
    distance : (n_t,) float64
        Distance from the warped target vertex to that point (the offset ``d`` along ``N``).
    target_regions, source_regions : (n_t,), (n_s,) int64
        Super-triangle labels (:mod:`lifelike.rig.regions`).
    landmark_vertices : (68,) int64
        Target vertex nearest to each target landmark (kept out of the smoothing, section 4.6.2).
    scale : float
        Procrustes scale source -> target.
    face_size : float
        Target landmark box diagonal (target units).
    n_source : int
    """

    matrix: sp.csr_matrix
    source_triangle: np.ndarray
    barycentric: np.ndarray
    distance: np.ndarray
    target_regions: np.ndarray
    source_regions: np.ndarray
    landmark_vertices: np.ndarray
    scale: float
    face_size: float
    n_source: int

    @property
    def n_target(self) -> int:
        return int(self.source_triangle.shape[0])

    def apply(self, deltas: np.ndarray) -> np.ndarray:
        """Transfer source displacements ``(K, n_s, 3)`` (or ``(n_s, 3)``) to the target, unsmoothed."""
        d = np.asarray(deltas, np.float64)
        single = d.ndim == 2
        d = d[None] if single else d
        if d.shape[1:] != (self.n_source, 3):
            raise TemplateError(f"deltas of shape {d.shape[1:]} do not fit a source of {self.n_source} vertices")
        flat = d.reshape(d.shape[0], -1).T  # (3 n_s, K)
        out = (self.matrix @ flat).T.reshape(d.shape[0], self.n_target, 3)
        return out[0] if single else out


def _warp_jacobians(rbf: RBFInterpolator, points: np.ndarray, step: float) -> np.ndarray:
    """Central-difference Jacobians ``(n, 3, 3)`` of ``x -> x + rbf(x)``."""
    jac = np.repeat(np.eye(3)[None], len(points), axis=0)
    for axis in range(3):
        h = np.zeros(3)
        h[axis] = step
        jac[:, :, axis] += (rbf(points + h) - rbf(points - h)) / (2 * step)
    return jac


@dataclass(frozen=True)
class ElementMatching:
    """How each warped target vertex finds its source element (section 4.5.2's projection).

    One bundle for :func:`build_mapping` and :func:`lifelike.rig.transfer.build_symmetric_mapping`,
    which match elements the same way after different warps.

    Attributes
    ----------
    restrict_to_regions : bool
        Project only onto source triangles of the target vertex's super-triangle (section 4.5.2).
    falloff : (float, float)
        Target vertices farther than ``falloff[0]`` face sizes from the source surface get their
        displacement faded out, reaching 0 at ``falloff[1]`` (surface the source does not have).
    knn : int
        ``K`` of the iterative KNN repair of the super-triangle labels.
    projection : {"view", "closest"}
        How a warped target vertex finds its source element: along the face's frontal axis (the
        thesis's projection on the XY plane; continuous where the two faces' depth profiles
        differ, e.g. a flat photo reconstruction over a sculpted template), falling back to the
        closest point where no source element lies in front or behind (holes, outside); or the
        exact closest point in 3D.
    view_offset : float
        With ``"view"``: a target vertex whose in-line element is farther than ``1.5 x`` its
        closest distance plus this (face sizes) is hidden from the front (the inside of a lip)
        and keeps its closest point.
    split_lips : bool
        A target vertex of one lip is matched only to source elements with no vertex of the other
        lip (:func:`lifelike.rig.regions.lip_sides`, on both faces): the inner-lip landmarks
        do not separate the lips of a closed mouth exactly.
    """

    restrict_to_regions: bool = True
    falloff: tuple[float, float] = (0.08, 0.2)
    knn: int = 2
    projection: str = "view"
    view_offset: float = 0.01
    split_lips: bool = True

    def __post_init__(self):
        if self.projection not in ("view", "closest"):
            raise ValueError(f"projection must be 'view' or 'closest', not {self.projection!r}")


def warp_points(rbf: RBFInterpolator, points: np.ndarray) -> np.ndarray:
    """``points + rbf(points)`` ``(n, 3)``, in chunks that bound the spline's working memory."""
    out = np.empty_like(points)
    for a in range(0, len(points), 100_000):
        out[a:a + 100_000] = points[a:a + 100_000] + rbf(points[a:a + 100_000])
    return out


def build_mapping(source_vertices, source_triangles, source_landmarks, target_vertices, target_triangles,
                  target_landmarks, *, frame_correction: float = 0.0, warp_smoothing: float = 1e-3,
                  matching: ElementMatching = ElementMatching(),
                  lip_labels: tuple[np.ndarray, np.ndarray] | None = None) -> ExpressionMapping:
    """Build the mapping of Eqs. (4.3)-(4.6) from a source rig's rest shape to a target mesh.

    Parameters
    ----------
    source_vertices : (n_s, 3) float
    source_triangles : (m_s, 3) int
    source_landmarks : (68, 3) float
        iBUG-68 points on the source surface, in the source's frame.
    target_vertices : (n_t, 3) float
    target_triangles : (m_t, 3) int
    target_landmarks : (68, 3) float
        The same 68 points on the target, in the target's frame (any units, any orientation).
    frame_correction : float in [0, 1]
        How much of the local frame change ``epsilon(T)`` (the warp's inverse Jacobian) to apply to
        the displacements on top of the global similarity: 0 = only the Procrustes rotation and
        scale, 1 = the full local scale and orientation of Eq. (4.6).
    warp_smoothing : float
        Thin-plate-spline regularisation, relative to the squared face size.
    matching : ElementMatching
        How target vertices find their source elements.
    lip_labels : ((n_s,), (n_t,)) int8, optional
        The two meshes' lip sides, if already known (:func:`lifelike.rig.regions.lip_sides` of each
        mesh in its own frame; default: computed here from the given vertices and landmarks).

    Returns
    -------
    ExpressionMapping
    """
    vs = np.asarray(source_vertices, np.float64)
    fs = np.asarray(source_triangles, np.int64)
    vt = np.asarray(target_vertices, np.float64)
    ft = np.asarray(target_triangles, np.int64)
    validate_mesh_arrays(vs, fs, "template")
    validate_mesh_arrays(vt, ft, "target mesh")
    ls = np.asarray(source_landmarks, np.float64)
    lt = np.asarray(target_landmarks, np.float64)
    face_frame(ls), face_frame(lt)  # validates both landmark sets

    s, rot, shift = similarity_procrustes(ls, lt)
    vs_a = s * vs @ rot.T + shift
    ls_a = s * ls @ rot.T + shift
    size = _face_size(lt)
    reg_t = classify_vertices(vt, vertex_adjacency(ft, len(vt)), lt, k=matching.knn)
    reg_s = classify_vertices(vs_a, vertex_adjacency(fs, len(vs)), ls_a, k=matching.knn)

    rbf = RBFInterpolator(lt, ls_a - lt, kernel="thin_plate_spline", degree=1,
                          smoothing=warp_smoothing * size**2 / 68)
    warped = warp_points(rbf, vt)
    if matching.split_lips and lip_labels is None:
        # Each mesh's own topology and landmarks decide (not the warp): the same labels both ways.
        lip_labels = (lip_sides(vs, fs, ls), lip_sides(vt, ft, lt))
    tri, bary, dist = _match_elements(warped, reg_t, vs_a, fs, reg_s[fs], face_frame(ls_a).axes, size, matching,
                                      lip_labels if matching.split_lips else None)

    a0, a1 = matching.falloff
    fade = np.clip((a1 * size - dist) / max((a1 - a0) * size, 1e-300), 0.0, 1.0)
    if frame_correction:
        eps = np.linalg.inv(_warp_jacobians(rbf, vt, 1e-3 * size))
        eps = np.eye(3) + frame_correction * (eps - np.eye(3))
        blocks = eps @ (s * rot)  # (n_t, 3, 3)
    else:
        blocks = np.broadcast_to(s * rot, (len(vt), 3, 3))
    matrix = _sparse_mapping(tri, bary * fade[:, None], fs, blocks, len(vt), len(vs))
    _, lm_vertices = cKDTree(vt).query(lt)
    logger.debug("mapping built: %d target vertices onto %d source triangles (median offset %.3g)",
                 len(vt), len(fs), float(np.median(dist)))
    return ExpressionMapping(matrix=matrix, source_triangle=tri, barycentric=bary, distance=dist,
                             target_regions=reg_t, source_regions=reg_s,
                             landmark_vertices=np.asarray(lm_vertices, np.int64), scale=float(s),
                             face_size=size, n_source=len(vs))


def _match_elements(warped, target_regions, vs, fs, tri_regions, axes, size, matching: ElementMatching,
                    lip_labels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source element, barycentric coordinates and distance ``(n_t,), (n_t, 3), (n_t,)`` of each
    warped target vertex (Eq. (4.5)'s projection), each lip's vertices onto that lip's elements.

    ``vs`` are the aligned source vertices, ``tri_regions`` ``(m_s, 3)`` the regions of each source
    element's corners (an element belongs to the regions of its vertices), ``lip_labels`` the two
    meshes' lip sides or None (no lip split).
    """
    n_t = len(warped)
    # (target vertices, source elements they may use): by lip side, or all with all.
    groups = [(np.ones(n_t, bool), np.ones(len(fs), bool))]
    if lip_labels is not None:
        side_s, side_t = lip_labels
        side_s = np.asarray(side_s)[fs]
        groups = [(side_t == 0, np.ones(len(fs), bool)), (side_t == 1, ~(side_s == -1).any(axis=1)),
                  (side_t == -1, ~(side_s == 1).any(axis=1))]
    tri = np.empty(n_t, np.int64)
    bary = np.empty((n_t, 3))
    dist = np.empty(n_t)
    winding = _winding(warped, vs, fs, axes)
    for points, elements in groups:
        if not points.any():
            continue
        ids = np.flatnonzero(elements)
        args = (warped[points], target_regions[points], vs, fs[ids], tri_regions[ids], matching.restrict_to_regions)
        found = _project(*args)
        if matching.projection == "view":
            found = _project_view(*args, axes, found, matching.falloff[1] * size, matching.view_offset * size, winding)
        tri[points], bary[points], dist[points] = ids[found[0]], found[1], found[2]
    return tri, bary, dist


def _project(points, point_regions, vs, fs, tri_regions, restrict):
    """Closest point on the source triangles allowed for each point's region (Eq. (4.5)'s projection)."""
    centroids = vs[fs].mean(axis=1)
    tree = cKDTree(centroids)
    k = min(_CANDIDATES, len(fs))
    n = len(points)
    best_tri = np.empty(n, np.int64)
    best_bary = np.empty((n, 3))
    best_d2 = np.empty(n)
    for a in range(0, n, _CHUNK):
        p = points[a:a + _CHUNK]
        _, cand = tree.query(p, k=k)
        cand = cand.reshape(len(p), k)
        flat = cand.ravel()
        tri_v = vs[fs[flat]]
        pp = np.repeat(p, k, axis=0)
        bary, d2 = closest_point_on_triangles(pp, tri_v[:, 0], tri_v[:, 1], tri_v[:, 2])
        d2 = d2.reshape(len(p), k)
        if restrict:
            allowed = (tri_regions[cand] == point_regions[a:a + _CHUNK, None, None]).any(axis=2)
            allowed[~allowed.any(axis=1)] = True  # no candidate in the region: take the nearest
            d2 = np.where(allowed, d2, np.inf)
        j = d2.argmin(axis=1)
        rows = np.arange(len(p))
        best_tri[a:a + _CHUNK] = cand[rows, j]
        best_bary[a:a + _CHUNK] = bary.reshape(len(p), k, 3)[rows, j]
        best_d2[a:a + _CHUNK] = d2[rows, j]
    return best_tri, best_bary, np.sqrt(best_d2)


def _winding(points, vs, fs, axes) -> float:
    """+1 or -1: the sign of the frontal normal of the source elements in front of the points."""
    p2 = points @ axes[:2].T
    q = vs @ axes.T
    t2 = q[fs][:, :, :2]
    normal_z = np.cross(q[fs[:, 1]] - q[fs[:, 0]], q[fs[:, 2]] - q[fs[:, 0]])[:, 2]
    near_face = (np.abs(t2.mean(axis=1) - p2.mean(axis=0)) < 0.3 * np.ptp(p2, axis=0)).all(axis=1)
    return float(np.sign(normal_z[near_face].sum() or 1.0))


def _project_view(points, point_regions, vs, fs, tri_regions, restrict, axes, fallback, max_gap, hidden_tol,
                  winding):
    """Along the frontal axis: the front-most source element in line with each point (a z-buffer)."""
    p2, pz = points @ axes[:2].T, points @ axes[2]
    q = vs @ axes.T  # (n_s, 3): frontal x, y, depth
    t2 = q[fs][:, :, :2]
    area = (t2[:, 1, 0] - t2[:, 0, 0]) * (t2[:, 2, 1] - t2[:, 0, 1]) - (t2[:, 2, 0] - t2[:, 0, 0]) * (t2[:, 1, 1] - t2[:, 0, 1])
    # Only elements facing the viewer (the back of the head and the mouth's inside are not what a
    # frontal view of the source shows); the winding's sign is taken from the face (_winding).
    normal_z = np.cross(q[fs[:, 1]] - q[fs[:, 0]], q[fs[:, 2]] - q[fs[:, 0]])[:, 2]
    facing = normal_z * winding > 0
    usable = facing & (np.abs(area) > 1e-12 * max(float(np.ptp(q[:, 0])) ** 2, 1e-300))
    ids = np.flatnonzero(usable)
    tree = cKDTree(t2[ids].mean(axis=1))
    k = min(_CANDIDATES, len(ids))
    tri, bary, dist = (x.copy() for x in fallback)
    for a in range(0, len(points), _CHUNK):
        pa = p2[a:a + _CHUNK]
        _, cand = tree.query(pa, k=k)
        cand = ids[cand.reshape(len(pa), k)]
        t = t2[cand]  # (b, k, 3, 2)
        d0, d1, d2 = t[:, :, 0], t[:, :, 1], t[:, :, 2]
        det = area[cand]
        l1 = ((pa[:, None, 0] - d0[..., 0]) * (d2[..., 1] - d0[..., 1]) - (d2[..., 0] - d0[..., 0]) * (pa[:, None, 1] - d0[..., 1])) / det
        l2 = ((d1[..., 0] - d0[..., 0]) * (pa[:, None, 1] - d0[..., 1]) - (pa[:, None, 0] - d0[..., 0]) * (d1[..., 1] - d0[..., 1])) / det
        b = np.stack([1 - l1 - l2, l1, l2], axis=2)
        inside = (b >= -1e-9).all(axis=2)
        depth = np.einsum("bkj,bkj->bk", b, q[fs[cand]][..., 2])
        gap = np.abs(depth - pz[a:a + _CHUNK, None])
        inside &= gap < max_gap
        front = -depth  # smaller = nearer the viewer: what a frontal photo of the source shows
        if restrict:
            allowed = (tri_regions[cand] == point_regions[a:a + _CHUNK, None, None]).any(axis=2)
            pref = inside & allowed
            use = np.where(pref.any(axis=1)[:, None], pref, inside)
        else:
            use = inside
        front = np.where(use, front, np.inf)
        j = front.argmin(axis=1)
        rows = np.arange(len(pa))
        hit = np.isfinite(front[rows, j])
        # A point hidden from the front (inside of a lip, an eyelid rim) is much nearer some
        # element than the one in line with it: it keeps its closest point.
        near = dist[a:a + _CHUNK]
        hit &= (gap[rows, j] <= 1.5 * near + hidden_tol) & (near > 1e-6 * hidden_tol)  # on it: exact
        sel = a + np.flatnonzero(hit)
        tri[sel] = cand[rows, j][hit]
        bary[sel] = np.clip(b[rows, j][hit], 0.0, 1.0)
        bary[sel] /= bary[sel].sum(axis=1, keepdims=True)
        dist[sel] = gap[rows, j][hit]
    return tri, bary, dist


def _sparse_mapping(tri, weights, fs, blocks, n_t, n_s) -> sp.csr_matrix:
    """``(3 n_t, 3 n_s)`` matrix with block ``weights[i, c] * blocks[i]`` at (i, fs[tri[i], c])."""
    corners = fs[tri]  # (n_t, 3)
    rows = (3 * np.arange(n_t)[:, None, None, None] + np.arange(3)[None, None, :, None])
    cols = (3 * corners[:, :, None, None] + np.arange(3)[None, None, None, :])
    vals = weights[:, :, None, None] * blocks[:, None, :, :]
    rows = np.broadcast_to(rows, vals.shape).ravel()
    cols = np.broadcast_to(cols, vals.shape).ravel()
    m = sp.csr_matrix((vals.ravel(), (rows, cols)), shape=(3 * n_t, 3 * n_s))
    m.sum_duplicates()
    return m
