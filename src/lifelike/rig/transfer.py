"""Expression transfer onto a target mesh (section 4.6): ``v(alpha) = v(0) + d(alpha)``, Eq. (4.7).

:class:`ExpressionTransfer` builds the mapping (:func:`lifelike.rig.mapping.build_mapping`) and the
smoother (:class:`lifelike.rig.smoothing.TVSmoother`) once for a template/target pair and then
transfers any number of blendshapes (60 ARKit shapes, or every frame of a video);
:func:`transfer_expressions` is the one-shot wrapper that returns a :class:`Rig`.
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import RBFInterpolator
from scipy.sparse.linalg import spsolve

from lifelike.errors import TemplateError
from lifelike.face.landmarks import IBUG68
from lifelike.rig.geometry import similarity_procrustes, vertex_adjacency
from lifelike.rig.mapping import ExpressionMapping, build_mapping
from lifelike.rig.smoothing import TVSmoother, _incidence
from lifelike.rig.templates import Template
from lifelike.types import Landmarks, Mesh

__all__ = ["Rig", "ExpressionTransfer", "build_symmetric_mapping", "mapping_seams", "transfer_expressions", "target_landmarks68", "write_expression_objs"]

logger = logging.getLogger(__name__)

_FOLD_SAFETY = 0.1  # fold screen at a tenth of its bound: a target edge may span several source elements
_UNFOLD_RINGS = (2, 4, 8, 16, 32)  # rims of the harmonic fill around the folds, tried in turn
_SLIVER_RINGS = 2  # widest rim for folds of slivers
_SLIVER_COS = 0.8  # a sliver's normal is over 37 degrees from its neighbourhood's
_SLIVER_SHARE = 0.3  # share of slivers around a triangle that makes its neighbourhood noisy


@dataclass(frozen=True)
class Rig:
    """A target mesh with named blendshapes.

    Attributes
    ----------
    rest : Mesh
        The target at rest ``S_T(0)`` (its own space, e.g. image space).
    names : tuple of str
        ``K`` blendshape names.
    deltas : (K, N, 3) float32
        ``d(alpha)`` per blendshape, in the rest mesh's space and units.
    """

    rest: Mesh
    names: tuple[str, ...]
    deltas: np.ndarray

    def shape(self, name: str | int, weight: float = 1.0) -> np.ndarray:
        """Vertices ``(N, 3)`` of ``v(0) + weight d(name)``, Eq. (4.7)."""
        k = self.names.index(name) if isinstance(name, str) else int(name)
        return self.rest.vertices + weight * self.deltas[k].astype(np.float64)

    def mesh(self, name: str | int, weight: float = 1.0) -> Mesh:
        """The rest mesh moved to one blendshape (same triangles, uv and pixels; no normals)."""
        return Mesh(self.shape(name, weight), self.rest.triangles, uv=self.rest.uv, pixel=self.rest.pixel)


def target_landmarks68(landmarks, target: Mesh | None = None) -> np.ndarray:
    """68 target landmarks ``(68, 3)`` from :class:`Landmarks` (478 points), a (478, 3) or (68, 3) array.

    With ``landmarks=None`` they are found on ``target`` itself (rendered frontally; the mesh must be
    in image space: y down, facing the camera at -z).
    """
    if landmarks is None:
        if target is None:
            raise TemplateError("no target landmarks given and no mesh to find them on")
        from lifelike.rig.landmarks import template_landmarks

        flip = np.array([1.0, -1.0, -1.0])
        return template_landmarks(Mesh(target.vertices * flip, target.triangles)) * flip
    pts = landmarks.points if isinstance(landmarks, Landmarks) else np.asarray(landmarks, np.float64)
    if pts.shape == (478, 3) or pts.shape == (468, 3):
        pts = pts[IBUG68]
    if pts.shape != (68, 3):
        raise TemplateError(f"expected 68 or 478 3D landmarks, got an array of shape {pts.shape}")
    return np.asarray(pts, np.float64)


def _folded(rest: np.ndarray, moved: np.ndarray, triangles: np.ndarray, grow: bool = True) -> np.ndarray:
    """(m,) bool: triangles that the move turns over (with ``grow``: or that touch one that does)."""
    t = triangles
    n0 = np.cross(rest[t[:, 1]] - rest[t[:, 0]], rest[t[:, 2]] - rest[t[:, 0]])
    n1 = np.cross(moved[t[:, 1]] - moved[t[:, 0]], moved[t[:, 2]] - moved[t[:, 0]])
    bad = np.einsum("ij,ij->i", n0, n1) < 0
    if not grow:
        return bad
    near = np.zeros(len(rest), bool)
    near[t[bad].ravel()] = True
    return near[t].any(axis=1)


def mapping_seams(mapping: ExpressionMapping, source: Mesh, target: Mesh, stretch: float = 3.0,
                  floor: float = 0.005) -> np.ndarray:
    """Target vertices ``(n_t,) bool`` on an edge whose two ends land far apart on the source.

    An edge is a seam when its mapped source points are more than ``stretch`` times farther apart
    (after the Procrustes scale) than its ends on the target, and than ``floor`` face sizes: a
    super-triangle border, a lip line that the target bridges, a hole of the source. Only there
    can the transferred field tear. The floor makes it a jump of the map, whatever the target's
    resolution (without it a 200k grid's fine edges flag the merely steep parts of the map too).
    """
    tri = source.triangles[mapping.source_triangle]
    p = np.einsum("kj,kjc->kc", mapping.barycentric, source.vertices[tri]) * mapping.scale
    t = target.triangles
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    lt = np.linalg.norm(target.vertices[e[:, 0]] - target.vertices[e[:, 1]], axis=1)
    ls = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    seam = ls > stretch * np.maximum(lt, floor * mapping.face_size)
    out = np.zeros(target.n_vertices, bool)
    out[e[seam].ravel()] = True
    return out


def build_symmetric_mapping(source_vertices, source_triangles, source_landmarks, target_vertices, target_triangles,
                            target_landmarks, *, warp_smoothing: float = 1e-3, **options) -> ExpressionMapping:
    """The mapping of Eqs. (4.3)-(4.6) built half-way between the two faces (inverse-consistent).

    :func:`lifelike.rig.mapping.build_mapping` warps the target onto the source by a thin-plate
    spline through the landmark pairs; the spline the other way round is not its inverse, so a
    round trip source -> target -> source lands next to where it started (1-3 mm at the lips, where
    the deltas change fastest). Here both faces are warped, after the similarity Procrustes of
    Algorithm 3, onto the mean of their landmarks, and the elements are matched there: swapping
    source and target gives the same meeting point, so the two directions agree. The expression
    displacements are carried by the global similarity only (``frame_correction = 0``).

    Parameters
    ----------
    source_vertices, source_triangles, source_landmarks, target_vertices, target_triangles, target_landmarks :
        As for :func:`lifelike.rig.mapping.build_mapping`.
    warp_smoothing : float
        Thin-plate-spline regularisation, relative to the squared face size.
    **options :
        ``restrict_to_regions``, ``falloff``, ``knn``, ``projection``, ``view_offset`` of
        :func:`lifelike.rig.mapping.build_mapping` (not ``frame_correction``).

    Returns
    -------
    ExpressionMapping
        ``scale`` is the Procrustes scale source -> target, ``distance`` is measured between the
        warped surfaces (target units).
    """
    if options.get("frame_correction"):
        raise ValueError("the symmetric mapping carries no local frame correction; use build_mapping")
    vs = np.asarray(source_vertices, np.float64)
    vt = np.asarray(target_vertices, np.float64)
    ls = np.asarray(source_landmarks, np.float64)
    lt = np.asarray(target_landmarks, np.float64)
    s, rot, shift = similarity_procrustes(ls, lt)
    ls_a = s * ls @ rot.T + shift
    mid = 0.5 * (ls_a + lt)
    size = float(np.linalg.norm(lt.max(axis=0) - lt.min(axis=0)))
    smoothing = warp_smoothing * size**2 / 68
    warped_s = _tps_warp(ls_a, mid, smoothing, s * vs @ rot.T + shift)
    warped_t = _tps_warp(lt, mid, smoothing, vt)
    inner = build_mapping(warped_s, source_triangles, mid, warped_t, target_triangles, mid,
                          warp_smoothing=warp_smoothing, **options)
    # inner's blocks are its own (identity) Procrustes; swap in source -> target's rotation and scale.
    weights = _vertex_weights(inner.matrix, inner.scale * _procrustes_rotation(mid, mid), len(vs))
    matrix = sp.kron(weights, s * rot, format="csr")
    return replace(inner, matrix=matrix, scale=float(s))


def _tps_warp(src: np.ndarray, dst: np.ndarray, smoothing: float, points: np.ndarray) -> np.ndarray:
    rbf = RBFInterpolator(src, dst - src, kernel="thin_plate_spline", degree=1, smoothing=smoothing)
    out = np.empty_like(points)
    for a in range(0, len(points), 100_000):
        out[a:a + 100_000] = points[a:a + 100_000] + rbf(points[a:a + 100_000])
    return out


def _procrustes_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return similarity_procrustes(a, b)[1]


def _vertex_weights(matrix: sp.csr_matrix, block: np.ndarray, n_source: int) -> sp.csr_matrix:
    """``(n_t, n_s)`` weights ``w`` of a mapping matrix made of blocks ``w_ij * block``."""
    pick = sp.kron(sp.eye(n_source, format="csr"), np.linalg.inv(block)[:, [0]], format="csr")
    w = (matrix[0::3] @ pick).tocsr()
    w.eliminate_zeros()
    return w


class ExpressionTransfer:
    """Precompute-once transfer of a template's blendshapes to one target mesh.

    The build does everything that does not depend on a blendshape: the mapping (one ``(n_t, n_s)``
    weight matrix and one 3x3 similarity), the mapping's seams, and a compact sub-mesh around them
    (a few % of the target) with its ring neighbourhoods for the TV smoothing and its incidence for
    the unfolding. Applying it to ``K`` shapes is then one sparse product for all of them and, per
    shape, work on the sub-mesh only.

    Parameters
    ----------
    template : Template
        Must carry landmarks.
    target : Mesh
    landmarks : Landmarks or (68, 3) / (478, 3) array, optional
        The target's landmarks (default: found on the mesh, see :func:`target_landmarks68`).
    smooth : bool
        Apply the TV smoothing of Eq. (4.8) to the transferred displacements.
    symmetric : bool
        Build the mapping half-way between the faces (:func:`build_symmetric_mapping`, default);
        False: warp the target onto the source (:func:`lifelike.rig.mapping.build_mapping`).
    frame_correction, warp_smoothing, restrict_to_regions :
        See :func:`lifelike.rig.mapping.build_mapping` (``frame_correction`` needs ``symmetric=False``).
    smoothing_levels, data_weight, iterations :
        See :class:`lifelike.rig.smoothing.TVSmoother`.
    unfold : bool
        Relax the displacements around any triangle they fold: a harmonic fill over widening rims.
    keep_source_folds : bool
        Leave folded the triangles that lie over a part of the source that the shape folds itself
        (a lip rolling in, an eyelid closing over the eyeball). Default False: a height-field face
        mesh cannot fold there without showing a back face, so every fold is relaxed.
    workers : int, optional
        Threads for the per-shape smoothing and unfolding (default: the CPUs, at most 8).
    seams_only : bool
        Smooth only around the mapping's seams (:func:`mapping_seams`), which is where transferred
        displacements can be rough; the rest of the field is the source's own, already smooth.
    """

    def __init__(self, template: Template, target: Mesh, landmarks=None, *, smooth: bool = True,
                 symmetric: bool = True, frame_correction: float = 0.0, warp_smoothing: float = 1e-3,
                 restrict_to_regions: bool = True, smoothing_levels: int = 2, data_weight: float = 1.0,
                 iterations: int = 2, seams_only: bool = True, unfold: bool = True,
                 keep_source_folds: bool = False, workers: int | None = None):
        if template.landmarks is None:
            raise TemplateError(f"{template.source}: the template has no landmarks; build it with template_landmarks")
        self.template = template
        self.target = target
        self.landmarks = target_landmarks68(landmarks, target)
        args = (template.rest.vertices, template.rest.triangles, template.landmarks,
                target.vertices, target.triangles, self.landmarks)
        if symmetric and not frame_correction:
            self.mapping: ExpressionMapping = build_symmetric_mapping(
                *args, warp_smoothing=warp_smoothing, restrict_to_regions=restrict_to_regions)
        else:
            self.mapping = build_mapping(*args, frame_correction=frame_correction, warp_smoothing=warp_smoothing,
                                         restrict_to_regions=restrict_to_regions)
        self._linear = None
        if not frame_correction:
            s, rot, _ = similarity_procrustes(template.landmarks, self.landmarks)
            block = s * rot
            self._linear = (_vertex_weights(self.mapping.matrix, block, template.rest.n_vertices).astype(np.float32),
                            block.astype(np.float32))
        self.unfold = unfold
        self.keep_source_folds = keep_source_folds
        self.workers = int(workers) if workers else min(8, os.cpu_count() or 1)
        self._local = None
        if smooth or unfold:
            self._local = _SeamPatch(self.mapping, template.rest, target, smooth=smooth, seams_only=seams_only,
                                     levels=smoothing_levels, data_weight=data_weight, iterations=iterations)

    @property
    def smoother(self) -> TVSmoother | None:
        """The TV smoother of Eq. (4.8) on the seam patch (None without smoothing)."""
        return self._local.smoother if self._local is not None else None

    def apply_linear(self, deltas: np.ndarray) -> np.ndarray:
        """Unsmoothed target displacements ``(K, N_t, 3) float32`` (Eqs. (4.5)-(4.6)), all shapes at once."""
        d = np.asarray(deltas)
        single = d.ndim == 2
        d = d[None] if single else d
        if self._linear is None:
            out = self.mapping.apply(d).astype(np.float32)
        else:
            out = self._empty(d)
            for k in range(d.shape[0]):
                out[k] = self._product(d[k])
        return out[0] if single else out

    def _empty(self, deltas: np.ndarray) -> np.ndarray:
        if deltas.shape[1:] != (self.mapping.n_source, 3):
            raise TemplateError(f"deltas of shape {deltas.shape[1:]} do not fit a source of {self.mapping.n_source} vertices")
        return np.empty((deltas.shape[0], self.target.n_vertices, 3), np.float32)

    def _product(self, delta: np.ndarray) -> np.ndarray:
        """One shape ``(N_s, 3)`` -> ``(N_t, 3) float32``. One product per shape, written in place,
        is faster than one product with 3K columns followed by the (K, N_t, 3) transpose."""
        weights, block = self._linear
        return weights @ (np.asarray(delta, np.float32) @ block.T)

    def transfer(self, deltas: np.ndarray) -> np.ndarray:
        """Target displacements ``(K, N_t, 3) float32`` for source displacements ``(K, N_s, 3)``.

        One sparse product (Eqs. (4.5)-(4.6)) for all shapes, then per shape the TV smoothing of
        Eq. (4.8) and the unfolding on the seam patch, on ``workers`` threads (numpy releases the GIL).
        """
        src = np.asarray(deltas)
        single = src.ndim == 2
        src = src[None] if single else src
        d = self.apply_linear(src) if self._linear is None else self._empty(src)
        patch = self._local
        folds = self._source_folds(src) if patch is not None and self.unfold and self.keep_source_folds else None
        grad = self._source_gradients(src) if patch is not None and self.unfold else None

        def post(k: int) -> None:
            if self._linear is not None:
                d[k] = self._product(src[k])
            if patch is not None:
                left = patch.process(d[k], folds[k] if folds is not None else None, self.unfold,
                                     grad[k] if grad is not None else None)
                if left:
                    logger.debug("blendshape %d: %d folded triangles left after unfolding", k, left)

        if self.workers > 1 and d.shape[0] > 1:
            with ThreadPoolExecutor(max_workers=self.workers) as pool:
                list(pool.map(post, range(d.shape[0])))
        else:
            for k in range(d.shape[0]):
                post(k)
        return d[0] if single else d

    def _source_gradients(self, source_deltas: np.ndarray) -> np.ndarray:
        """``(K, m_s) float32``: per shape, the largest relative edge change ``|d_i - d_j| / |v_i - v_j|``
        of each source element (the gradient of its barycentric-linear displacement field)."""
        src = self.template.rest
        v, t = src.vertices, src.triangles
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        length = np.maximum(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1), 1e-300).astype(np.float32)
        d = np.ascontiguousarray(np.asarray(source_deltas, np.float32).transpose(1, 0, 2))  # (n_s, K, 3)
        rel = np.linalg.norm(d[e[:, 0]] - d[e[:, 1]], axis=2) / length[:, None]  # (3 m_s, K)
        return np.ascontiguousarray(rel.reshape(3, len(t), -1).max(axis=0).T)

    def _source_folds(self, source_deltas: np.ndarray) -> np.ndarray:
        """``(K, m_s) bool``: source triangles each shape folds, or that touch one it folds."""
        src = self.template.rest
        v, t = src.vertices, src.triangles
        n0 = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        p = v[None] + np.asarray(source_deltas, np.float64)
        n1 = np.cross(p[:, t[:, 1]] - p[:, t[:, 0]], p[:, t[:, 2]] - p[:, t[:, 0]])
        bad = np.einsum("jc,kjc->kj", n0, n1) < 0
        near = (sp.csr_matrix(bad.astype(np.float32)) @ _incidence(t, len(v)).T).toarray() > 0
        return near[:, t].any(axis=2)

    def inherited_folds(self, source_delta: np.ndarray, triangles: np.ndarray | None = None) -> np.ndarray:
        """Which target triangles (all, or the given indices) lie over a part of the source that
        this shape folds itself: ``(m_t,)`` or ``(len(triangles),)`` bool."""
        src = self.template.rest
        folded = _folded(src.vertices, src.vertices + np.asarray(source_delta, np.float64), src.triangles)
        t = self.target.triangles if triangles is None else self.target.triangles[triangles]
        return folded[self.mapping.source_triangle][t].any(axis=1)

    def new_folds(self, source_delta: np.ndarray, target_delta: np.ndarray) -> int:
        """Target triangles that ``target_delta`` folds where the source shape folds nothing."""
        t = self.target.triangles
        v = self.target.vertices
        flipped = _folded(v, v + np.asarray(target_delta, np.float64), t, grow=False)
        return int(np.count_nonzero(flipped & ~self.inherited_folds(source_delta)))

    def rig(self) -> Rig:
        """All the template's blendshapes on the target."""
        return Rig(rest=self.target, names=self.template.names, deltas=self.transfer(self.template.deltas))


class _SeamPatch:
    """The post-processing of the transferred displacements, prepared once per target.

    Transferred displacements can only be rough (Eq. (4.8)) where the mapping tears
    (:func:`mapping_seams`); everywhere else they are the source's own smooth field. So the TV
    smoothing runs on a compact copy of the seams and ``levels`` rings around them (a few % of the
    target). Folds are looked for, per shape, among the triangles the shape moves, and relaxed
    by a harmonic fill of the displacement over widening rims around them (:func:`_harmonic_fill`).
    """

    def __init__(self, mapping: ExpressionMapping, source: Mesh, target: Mesh, *, smooth: bool, seams_only: bool,
                 levels: int, data_weight: float, iterations: int):
        t = target.triangles
        self.target = target
        self.adjacency = vertex_adjacency(t, target.n_vertices)
        self.incidence = _incidence(t, target.n_vertices)
        self.rest_normals = np.cross(target.vertices[t[:, 1]] - target.vertices[t[:, 0]],
                                     target.vertices[t[:, 2]] - target.vertices[t[:, 0]])
        self.source_triangle = mapping.source_triangle
        self.rest32 = target.vertices.astype(np.float32)  # the fold test runs on float32 deltas
        self.rest_normals32 = self.rest_normals.astype(np.float32)
        # Slivers: triangles turned over 60 degrees away from the mean normal around them (noise).
        unit = self.rest_normals / np.maximum(np.linalg.norm(self.rest_normals, axis=1, keepdims=True), 1e-300)
        around = self.incidence @ self.rest_normals  # (n, 3): area-weighted, per vertex
        around = around[t].sum(axis=1)
        around /= np.maximum(np.linalg.norm(around, axis=1, keepdims=True), 1e-300)
        sliver = np.einsum("ij,ij->i", unit, around) < _SLIVER_COS
        # ... and any triangle in a neighbourhood of them (a noisy scan), where a fold is the noise.
        share = (self.incidence @ sliver.astype(np.float32)) / np.maximum(np.diff(self.incidence.indptr), 1)
        self.sliver = sliver | (share[t].mean(axis=1) > _SLIVER_SHARE)
        self._screen_folds(mapping, source, target)
        self.smoother = None
        self.vertices = np.zeros(0, np.int64)
        if smooth:
            seams = mapping_seams(mapping, source, target) if seams_only else np.ones(target.n_vertices, bool)
            inside = _dilate(self.adjacency, seams, levels + 1)
            tri = np.flatnonzero(inside[t].all(axis=1))
            self.vertices = np.flatnonzero(inside)
            local = np.full(target.n_vertices, -1, np.int64)
            local[self.vertices] = np.arange(self.vertices.size)
            fixed = local[mapping.landmark_vertices]
            self.smoother = TVSmoother(local[t[tri]], self.vertices.size, levels=levels, data_weight=data_weight,
                                       iterations=iterations, fixed=fixed[fixed >= 0], region=seams[self.vertices])

    def _screen_folds(self, mapping: ExpressionMapping, source: Mesh, target: Mesh) -> None:
        """What :meth:`process` needs to find, from the source shape alone, where the target may fold.

        The transferred field is the source's, barycentric-linear on each source element, carried
        by the similarity: a target edge whose ends map ``m`` apart (target units) changes by at
        most ``r m``, ``r`` the largest relative edge change of the source elements involved. A
        triangle turns over only if its corners move relative to each other by at least ``D_min``
        (from ``|n0 . n1 - |n0|^2| <= |n0| (L D + D^2)``, ``L`` the two edges' length), so only
        triangles with ``r * reach >= 1``, ``reach = max m / D_min``, can fold; the test is made
        at half that bound.
        """
        t, vt = target.triangles, target.vertices
        p = np.einsum("kj,kjc->kc", mapping.barycentric, source.vertices[source.triangles[mapping.source_triangle]])
        p = p * mapping.scale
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

    def process(self, delta: np.ndarray, source_folds: np.ndarray | None, unfold_folds: bool,
                source_gradient: np.ndarray | None = None) -> int:
        """Smooth and unfold one shape's target displacements ``(N_t, 3)`` in place; folds left.

        ``source_gradient (m_s,)``: the shape's largest relative edge change per source element
        (:meth:`ExpressionTransfer._source_gradients`); target triangles over elements with
        ``gradient * reach`` below the screen's bound cannot fold and are not tested.
        """
        if self.smoother is not None and self.vertices.size:
            d = delta[self.vertices].astype(np.float64)
            if d.any():
                self.smoother.smooth_inplace(d)
                delta[self.vertices] = d
        if not unfold_folds:
            return 0
        t = self.target.triangles
        hot = np.flatnonzero(source_gradient * self.source_reach >= _FOLD_SAFETY)
        if hot.size == 0:
            return 0
        mark = np.zeros(len(t), bool)
        mark[self.source_to_target[hot].indices] = True
        moving = np.flatnonzero(mark)
        folded = np.zeros(len(t), bool)
        folded[moving] = self._flipped(delta, moving)
        if source_folds is not None:
            # Folds the source has itself (a lip rolling in) may be the expression: keep them.
            folded &= ~source_folds[self.source_triangle[t]].any(axis=1)
        bad = np.flatnonzero(folded)
        if bad.size == 0:
            return 0
        # Relax around the folds: the displacement there is replaced by the harmonic fill of its
        # values on the rim (one sparse solve, the smoothest ramp between what moves and what
        # does not), over wider and wider rims until nothing folds; the best result is kept.
        # Folds of slivers that stand out of their neighbourhood (a noisy scan: the noise folds
        # wherever the skin moves) get the narrow rims only: widening would flatten the expression.
        best, best_count = delta.copy(), bad.size
        current = best.copy()
        keep = None if source_folds is None else ~source_folds[self.source_triangle[t]].any(axis=1)
        for rings in _UNFOLD_RINGS:
            if rings > _SLIVER_RINGS:
                bad = bad[~self.sliver[bad]]
                if bad.size == 0:
                    break
            inside = np.zeros(len(delta), bool)
            inside[t[bad].ravel()] = True
            front = np.flatnonzero(inside)
            for _ in range(rings):
                front = self.adjacency[front].indices
                front = np.unique(front[~inside[front]])
                inside[front] = True
            region = np.flatnonzero(inside)
            _harmonic_fill(self.adjacency, current, region)
            near = np.unique(self.incidence[region].indices)
            folded[near] = self._flipped(current, near) if keep is None else self._flipped(current, near) & keep[near]
            bad = np.flatnonzero(folded)
            if bad.size < best_count:
                best, best_count = current.copy(), bad.size
            if bad.size == 0:
                break
        delta[:] = best
        return best_count

    def _flipped(self, delta: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        """``(len(triangles),) bool``: which of these triangles ``rest + delta`` turns over."""
        t = self.target.triangles[triangles]
        p = self.rest32[t] + delta[t]
        return np.einsum("ij,ij->i", self.rest_normals32[triangles], np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])) < 0


def _harmonic_fill(adjacency: sp.csr_matrix, delta: np.ndarray, region: np.ndarray) -> None:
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


def _dilate(adjacency, mask: np.ndarray, rings: int) -> np.ndarray:
    for _ in range(rings):
        mask = mask | (adjacency @ mask.astype(np.float32) > 0)
    return mask


def transfer_expressions(template: Template, target: Mesh, landmarks=None, **options) -> Rig:
    """One-shot: the template's blendshapes transferred to ``target`` (see :class:`ExpressionTransfer`)."""
    return ExpressionTransfer(template, target, landmarks, **options).rig()


def write_expression_objs(rig: Rig, folder: str | os.PathLike, *, transform=None, names=None) -> list[Path]:
    """One OBJ per expression (plus ``neutral.obj``) in ``folder``, via :func:`lifelike.io.obj.write_obj`.

    ``transform`` is an :class:`lifelike.io.units.ExportTransform` (image space -> metres) or None.
    """
    from lifelike.io.obj import write_obj

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_obj(out / "neutral.obj", rig.rest, transform=transform, name="neutral")]
    for name in names or rig.names:
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
        paths.append(write_obj(out / f"{safe}.obj", rig.mesh(name), transform=transform, name=safe))
    return paths
