"""Folded triangles in transferred blendshapes: where they can appear, and their repair (section 4.6).

A target triangle *folds* when ``v(0) + d(alpha)`` (Eq. (4.7)) turns it over, its normal more than
90 degrees from the rest normal. :class:`FoldRepair` is prepared once per template/target pair:

* a **screen** finds, from the source shape alone, the few target triangles a shape can fold (the
  transferred field is the source's barycentric-linear field carried by a similarity, so a target
  edge whose ends map ``m`` apart changes by at most ``r m``, ``r`` the largest relative edge change
  of the source elements under it);
* the **repair** moves the corners of each folded triangle by the least amount that turns it back
  (a projection onto the constraint "at least ``margin`` of the rest area, same side", in the rest
  triangle's own plane), Jacobi-averaged over the triangles sharing a corner and repeated on the
  folded triangles and their neighbours until none is folded. Only the folds' corners move, by
  about a triangle's size, so the expression is kept (the harmonic fill it replaces rebuilt the
  displacement over rims of up to 32 rings and removed up to half of a blink). Where the
  projection does not converge (a band compressed to nothing, e.g. a lid closing over a flat eye,
  the chin sliding over the neck), the displacement over the remaining folds and a rim of 1, 2,
  4 ... rings is replaced by its harmonic fill from the rim and the projection runs again, until
  the fills would change too much of the shape's motion.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from lifelike.rig.geometry import vertex_adjacency
from lifelike.types import Mesh

__all__ = ["FoldRepair", "folded_triangles", "source_gradients", "source_folds", "harmonic_fill", "incidence"]

logger = logging.getLogger(__name__)

_FOLD_SAFETY = 0.25  # the screen at a quarter of its bound: a target edge may span several source elements
_RELAX = 1.5  # over-relaxation of the Jacobi-averaged projection


def incidence(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    """``(n, m)`` 0/1 vertex-triangle incidence (float32 CSR)."""
    m = len(triangles)
    return sp.csr_matrix((np.ones(3 * m, np.float32), (np.asarray(triangles).ravel(), np.repeat(np.arange(m), 3))),
                         shape=(n, m))


def folded_triangles(rest: np.ndarray, moved: np.ndarray, triangles: np.ndarray, grow: bool = True) -> np.ndarray:
    """``(m,) bool``: triangles that the move turns over (with ``grow``: or that touch one that does)."""
    t = triangles
    n0 = np.cross(rest[t[:, 1]] - rest[t[:, 0]], rest[t[:, 2]] - rest[t[:, 0]])
    n1 = np.cross(moved[t[:, 1]] - moved[t[:, 0]], moved[t[:, 2]] - moved[t[:, 0]])
    bad = np.einsum("ij,ij->i", n0, n1) < 0
    if not grow:
        return bad
    near = np.zeros(len(rest), bool)
    near[t[bad].ravel()] = True
    return near[t].any(axis=1)


def source_gradients(source: Mesh, deltas: np.ndarray) -> np.ndarray:
    """``(K, m_s) float32``: per shape, the largest relative edge change ``|d_i - d_j| / |v_i - v_j|``
    of each source element (the gradient of its barycentric-linear displacement field)."""
    v, t = source.vertices, source.triangles
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    length = np.maximum(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1), 1e-300).astype(np.float32)
    d = np.ascontiguousarray(np.asarray(deltas, np.float32).transpose(1, 0, 2))  # (n_s, K, 3)
    rel = np.linalg.norm(d[e[:, 0]] - d[e[:, 1]], axis=2) / length[:, None]  # (3 m_s, K)
    return np.ascontiguousarray(rel.reshape(3, len(t), -1).max(axis=0).T)


def source_folds(source: Mesh, deltas: np.ndarray) -> np.ndarray:
    """``(K, m_s) bool``: source triangles each shape folds, or that touch one it folds."""
    v, t = source.vertices, source.triangles
    n0 = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    p = v[None] + np.asarray(deltas, np.float64)
    n1 = np.cross(p[:, t[:, 1]] - p[:, t[:, 0]], p[:, t[:, 2]] - p[:, t[:, 0]])
    bad = np.einsum("jc,kjc->kj", n0, n1) < 0
    near = (sp.csr_matrix(bad.astype(np.float32)) @ incidence(t, len(v)).T).toarray() > 0
    return near[:, t].any(axis=2)


def harmonic_fill(adjacency: sp.csr_matrix, delta: np.ndarray, region: np.ndarray) -> None:
    """Replace ``delta[region]`` in place by the harmonic (graph-Laplacian) interpolation of the
    values around it: ``L_RR x = A_RB delta_B``, a rigid move of the rim reproduced exactly."""
    rows = adjacency[region].tocoo()
    local = np.full(adjacency.shape[0], -1, np.int64)
    local[region] = np.arange(region.size)
    inside = local[rows.col] >= 0
    deg = np.bincount(rows.row, minlength=region.size).astype(np.float64)
    eps = 1e-9 * np.maximum(deg, 1.0)  # a region with no rim keeps its values
    lap = sp.csc_matrix((-np.ones(int(inside.sum())), (rows.row[inside], local[rows.col[inside]])),
                        shape=(region.size, region.size)) + sp.diags(deg + eps)
    rim = sp.csr_matrix((np.ones(int((~inside).sum())), (rows.row[~inside], rows.col[~inside])),
                        shape=(region.size, adjacency.shape[0]))
    rhs = rim @ delta + eps[:, None] * delta[region]
    delta[region] = spsolve(lap.tocsc(), rhs).reshape(region.size, 3)


class FoldRepair:
    """Find and repair the folds of transferred displacements on one target, prepared once.

    Parameters
    ----------
    source_triangle : (n_t,) int
        Source element under each target vertex (:attr:`ExpressionMapping.source_triangle`).
    source_points : (n_t, 3) float
        The mapped source point of each target vertex, scaled to target units.
    source : Mesh
        The template's rest mesh.
    target : Mesh
    margin : float
        The repair turns a folded triangle back until its moved normal keeps this share of the
        rest area on the rest side (``n0 . n1 >= margin |n0|^2``).
    iterations : int
        Projection sweeps per attempt.
    patch_rings : int
        Rings around the folds that the projection may move (the outermost of them stays fixed).
    fill_rings : tuple of int
        Rims of the harmonic fill tried, in turn, where the projection leaves folds.
    max_fill_change, max_inherited_change : float
        The fills stop before they change the shape's displacements by more than this share of
        its total motion (sum of lengths); the folds that are left stay. The second applies where
        the folds lie over the source's own folds.
    """

    def __init__(self, source_triangle: np.ndarray, source_points: np.ndarray, source: Mesh, target: Mesh, *,
                 margin: float = 0.3, iterations: int = 30, patch_rings: int = 4,
                 fill_rings: tuple[int, ...] = (1, 2, 4, 8, 16, 32), max_fill_change: float = 0.3,
                 max_inherited_change: float = 0.02):
        t = np.asarray(target.triangles, np.int64)
        self.triangles = t
        self.adjacency = vertex_adjacency(t, target.n_vertices)
        self.incidence = incidence(t, target.n_vertices)
        self.rest32 = target.vertices.astype(np.float32)  # the tests run on float32 deltas
        self.rest_normals = np.cross(target.vertices[t[:, 1]] - target.vertices[t[:, 0]],
                                     target.vertices[t[:, 2]] - target.vertices[t[:, 0]])
        self.rest_normals32 = self.rest_normals.astype(np.float32)
        # For the flip test n0 . ((e1 + q1) x (e2 + q2))
        #   = |n0|^2 + q2 . (n0 x e1) + q1 . (e2 x n0) + n0 . (q1 x q2),
        # q the corners' displacements relative to corner 0: fewer gathers than moving the corners.
        e1 = target.vertices[t[:, 1]] - target.vertices[t[:, 0]]
        e2 = target.vertices[t[:, 2]] - target.vertices[t[:, 0]]
        self._n0_e1 = np.cross(self.rest_normals, e1).astype(np.float32)
        self._e2_n0 = np.cross(e2, self.rest_normals).astype(np.float32)
        self._n0_n0 = np.einsum("ij,ij->i", self.rest_normals, self.rest_normals).astype(np.float32)
        self.margin = float(margin)
        self.iterations = int(iterations)
        self.patch_rings = max(int(patch_rings), 1)
        self.fill_rings = tuple(fill_rings)
        self.max_fill_change = float(max_fill_change)
        self.max_inherited_change = float(max_inherited_change)
        self.source_triangle = np.asarray(source_triangle, np.int64)
        self._screen(np.asarray(source_points, np.float64), source, target)

    def _screen(self, p: np.ndarray, source: Mesh, target: Mesh) -> None:
        """Per source element, the largest ``reach = m / D_min`` of the target triangles over it.

        A triangle turns over only if its corners move relative to each other by at least
        ``D_min`` (from ``|n0 . n1 - |n0|^2| <= |n0| (L D + D^2)``, ``L`` the two edges' length),
        so only triangles with ``r * reach >= 1`` can fold; they are tested from a quarter of that
        (a target edge may span several source elements; at a half no fold was missed on any
        benchmark kind, at a tenth 29-40 % of the triangles were tested instead of 20-34 %).
        """
        t, vt = self.triangles, target.vertices
        e0, e1 = vt[t[:, 1]] - vt[t[:, 0]], vt[t[:, 2]] - vt[t[:, 0]]
        length = np.linalg.norm(e0, axis=1) + np.linalg.norm(e1, axis=1)
        area2 = np.linalg.norm(self.rest_normals, axis=1)
        d_min = 0.5 * (np.sqrt(length**2 + 4 * area2) - length)
        m = np.stack([np.linalg.norm(p[t[:, a]] - p[t[:, b]], axis=1) for a, b in ((0, 1), (1, 2), (2, 0))], 1)
        reach = m.max(axis=1) / np.maximum(d_min, 1e-300)
        st = self.source_triangle[t]  # (m_t, 3) source element under each corner
        n_src = len(source.triangles)
        self.source_reach = np.zeros(n_src)
        np.maximum.at(self.source_reach, st.ravel(), np.repeat(reach, 3))
        rows = st.ravel()
        cols = np.repeat(np.arange(len(t)), 3)
        self.source_to_target = sp.csr_matrix((np.ones(rows.size, np.float32), (rows, cols)), shape=(n_src, len(t)))

    def candidates(self, source_gradient: np.ndarray) -> np.ndarray:
        """Target triangles ``(k,) int64`` that a shape with this source gradient ``(m_s,)`` may fold."""
        hot = np.flatnonzero(source_gradient * self.source_reach >= _FOLD_SAFETY)
        if hot.size == 0:
            return np.zeros(0, np.int64)
        mark = np.zeros(len(self.triangles), bool)
        mark[self.source_to_target[hot].indices] = True
        return np.flatnonzero(mark)

    def inherited(self, source_fold: np.ndarray, triangles: np.ndarray | None = None) -> np.ndarray:
        """``(m_t,)`` or ``(len(triangles),)`` bool: target triangles (all, or these) over source
        elements the shape folds itself (``source_fold (m_s,) bool``)."""
        t = self.triangles if triangles is None else self.triangles[triangles]
        return source_fold[self.source_triangle[t]].any(axis=1)

    def repair(self, delta: np.ndarray, source_gradient: np.ndarray, keep: np.ndarray | None = None,
               source_fold: np.ndarray | None = None) -> int:
        """Remove the folds of one shape's displacements ``(n_t, 3) float32`` in place.

        ``keep (m_t,) bool``: triangles left as they are. ``source_fold (m_s,) bool``: the source
        triangles the shape folds itself (:func:`source_folds`); where most of the folds left to
        fill lie over them, the fills may change only ``max_inherited_change`` of the motion (a
        corrective shape that pushes the lips through each other is that fold). Returns the
        number of folded triangles left.
        """
        tested = self.candidates(source_gradient)
        if tested.size == 0:
            return 0
        bad = tested[self._flipped(delta, tested)]
        if keep is not None:
            bad = bad[~keep[bad]]
        if bad.size == 0:
            return 0
        bad = self._project(delta, bad, keep)
        start = motion = None
        for rings in self.fill_rings:
            if bad.size == 0:
                break
            if start is None:
                start = delta.copy()
                motion = float(np.linalg.norm(start, axis=1).sum())
            last = delta.copy()
            harmonic_fill(self.adjacency, delta, self._grow(bad, rings))
            left = self._project(delta, self._folds_near(delta, self._grow(bad, rings + 1), keep), keep)
            cap = self.max_fill_change
            if source_fold is not None and self.inherited(source_fold, bad).mean() > 0.5:
                cap = self.max_inherited_change
            if np.linalg.norm(delta - start, axis=1).sum() > cap * motion:
                # The fill would remove the expression itself (a corrective shape that pushes the
                # lips through each other): keep the folds instead.
                delta[:] = last
                break
            bad = left
        if bad.size:
            logger.debug("%d folded triangles left after the repair", bad.size)
        return int(bad.size)

    def _grow(self, triangles: np.ndarray, rings: int) -> np.ndarray:
        """Vertices of ``triangles`` and ``rings`` rings around them."""
        inside = np.zeros(self.adjacency.shape[0], bool)
        inside[self.triangles[triangles].ravel()] = True
        front = np.flatnonzero(inside)
        for _ in range(rings):
            front = _gather(self.adjacency, front)
            front = np.unique(front[~inside[front]])
            inside[front] = True
        return np.flatnonzero(inside)

    def _folds_near(self, delta: np.ndarray, vertices: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
        near = _rows(self.incidence, vertices)
        bad = near[self._flipped(delta, near)]
        return bad if keep is None else bad[~keep[bad]]

    def _project(self, delta: np.ndarray, bad: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
        """Turn folded triangles back by least corner moves (in place); the folds left ``(k,)``.

        For a triangle with rest normal ``n0`` and moved corners ``p0, p1, p2``, the constraint
        ``c = n0 . ((p1 - p0) x (p2 - p0)) - margin |n0|^2 >= 0`` has the gradients
        ``(p1 - p2) x n0``, ``(p2 - p0) x n0``, ``n0 x (p1 - p0)`` (all in the rest plane); each
        violated triangle asks for the Gauss-Newton step ``-c grad / |grad|^2`` and each corner
        takes the mean of its triangles' requests (over-relaxed). The sweeps run on a local copy of
        the folds' neighbourhood (``patch_rings`` rings), whose outer ring stays fixed.
        """
        if bad.size == 0:
            return bad
        t = self.triangles
        vertices = self._grow(bad, self.patch_rings)
        local = np.full(len(self.rest32), -1, np.int64)
        local[vertices] = np.arange(vertices.size)
        tris = _rows(self.incidence, vertices)
        tris = tris[(local[t[tris]] >= 0).all(axis=1)]
        lt = local[t[tris]]
        movable = np.zeros(vertices.size, bool)
        movable[local[self._grow(bad, self.patch_rings - 1)]] = True
        base = self.rest32[vertices].astype(np.float64)
        disp = delta[vertices].astype(np.float64)
        moved = np.zeros(vertices.size, bool)
        n0 = self.rest_normals[tris]
        floor = self.margin * np.einsum("ij,ij->i", n0, n0)
        free = np.ones(tris.size, bool) if keep is None else ~keep[tris]
        for _ in range(self.iterations):
            p = base[lt] + disp[lt]  # (a, 3 corners, 3)
            e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
            area = _dot(n0, _cross(e1, e2))
            if not ((area < 0) & free).any():
                break
            viol = np.flatnonzero((area < floor) & free)
            nv = n0[viol]
            g = np.stack([_cross(p[viol, 1] - p[viol, 2], nv), _cross(e2[viol], nv), _cross(nv, e1[viol])], axis=1)
            step = (floor[viol] - area[viol]) / np.maximum(np.einsum("ijk,ijk->i", g, g), 1e-300)
            move = (step[:, None, None] * g).reshape(-1, 3)
            corners = lt[viol].ravel()
            count = np.bincount(corners, minlength=vertices.size)
            total = np.stack([np.bincount(corners, move[:, a], vertices.size) for a in range(3)], axis=1)
            go = movable & (count > 0)
            disp[go] += _RELAX * total[go] / count[go, None]
            moved |= go
        delta[vertices[moved]] = disp[moved].astype(delta.dtype)  # the others keep their exact values
        left = tris[self._flipped(delta, tris)]
        return left if keep is None else left[~keep[left]]

    def _flipped(self, delta: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        """``(len(triangles),) bool``: which of these triangles ``rest + delta`` turns over."""
        t = self.triangles[triangles]
        d0 = delta[t[:, 0]]
        q1, q2 = delta[t[:, 1]] - d0, delta[t[:, 2]] - d0
        n = self.rest_normals32[triangles]
        quadratic = (n[:, 0] * (q1[:, 1] * q2[:, 2] - q1[:, 2] * q2[:, 1])
                     + n[:, 1] * (q1[:, 2] * q2[:, 0] - q1[:, 0] * q2[:, 2])
                     + n[:, 2] * (q1[:, 0] * q2[:, 1] - q1[:, 1] * q2[:, 0]))
        linear = _dot(q2, self._n0_e1[triangles]) + _dot(q1, self._e2_n0[triangles])
        return self._n0_n0[triangles] + linear + quadratic < 0


def _rows(matrix: sp.csr_matrix, rows: np.ndarray) -> np.ndarray:
    """Sorted unique column indices of the given CSR rows (no sparse slicing: it is called often)."""
    return np.unique(_gather(matrix, rows))


def _gather(matrix: sp.csr_matrix, rows: np.ndarray) -> np.ndarray:
    """The column indices of the given CSR rows, row after row, repeats kept."""
    start, stop = matrix.indptr[rows], matrix.indptr[rows + 1]
    n = stop - start
    offsets = np.repeat(start - np.concatenate([[0], np.cumsum(n)[:-1]]), n)
    return matrix.indices[np.arange(int(n.sum())) + offsets]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(n, 3)`` arrays (np.cross's axis handling costs more here)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)
