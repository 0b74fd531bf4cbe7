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

from lifelike.errors import TemplateError, UsageError
from lifelike.face.landmarks import IBUG68
from lifelike.rig.folds import FoldRepair, folded_triangles, source_folds, source_gradients
from lifelike.rig.geometry import similarity_procrustes, vertex_adjacency
from lifelike.rig.mapping import ElementMatching, ExpressionMapping, build_mapping, warp_points
from lifelike.rig.regions import lip_sides
from lifelike.rig.smoothing import TVSmoother
from lifelike.rig.templates import Template
from lifelike.types import Landmarks, Mesh

__all__ = ["Rig", "ExpressionTransfer", "build_symmetric_mapping", "mapping_seams", "transfer_expressions", "target_landmarks68", "write_expression_objs"]

logger = logging.getLogger(__name__)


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


def mapping_seams(mapping: ExpressionMapping, source: Mesh, target: Mesh, stretch: float = 3.0,
                  floor: float = 0.005) -> np.ndarray:
    """Target vertices ``(n_t,) bool`` on an edge whose two ends land far apart on the source.

    An edge is a seam when its mapped source points are more than ``stretch`` times farther apart
    (after the Procrustes scale) than its ends on the target, and than ``floor`` face sizes: a
    super-triangle border, a lip line that the target bridges, a hole of the source. Only there
    can the transferred field tear. The floor makes it a jump of the map, whatever the target's
    resolution (without it a 200k grid's fine edges flag the merely steep parts of the map too).
    """
    p = _mapped_points(mapping, source)
    t = target.triangles
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    lt = np.linalg.norm(target.vertices[e[:, 0]] - target.vertices[e[:, 1]], axis=1)
    ls = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    seam = ls > stretch * np.maximum(lt, floor * mapping.face_size)
    out = np.zeros(target.n_vertices, bool)
    out[e[seam].ravel()] = True
    return out


def _mapped_points(mapping: ExpressionMapping, source: Mesh) -> np.ndarray:
    """``(n_t, 3)``: the source point each target vertex is matched to, scaled to target units."""
    tri = source.triangles[mapping.source_triangle]
    return np.einsum("kj,kjc->kc", mapping.barycentric, source.vertices[tri]) * mapping.scale


def build_symmetric_mapping(source_vertices, source_triangles, source_landmarks, target_vertices, target_triangles,
                            target_landmarks, *, warp_smoothing: float = 1e-3,
                            matching: ElementMatching = ElementMatching(),
                            lip_labels: tuple[np.ndarray, np.ndarray] | None = None) -> ExpressionMapping:
    """The mapping of Eqs. (4.3)-(4.6) built half-way between the two faces (inverse-consistent).

    :func:`lifelike.rig.mapping.build_mapping` warps the target onto the source by a thin-plate
    spline through the landmark pairs; the spline the other way round is not its inverse, so a
    round trip source -> target -> source lands next to where it started (1-3 mm at the lips, where
    the deltas change fastest). Here both faces are warped, after the similarity Procrustes of
    Algorithm 3, onto the mean of their landmarks, and the elements are matched there: swapping
    source and target gives the same meeting point, so the two directions agree. The expression
    displacements are carried by the global similarity only: there is no local frame correction
    (``build_mapping``'s ``frame_correction``) on this path.

    Parameters
    ----------
    source_vertices, source_triangles, source_landmarks, target_vertices, target_triangles, target_landmarks :
        As for :func:`lifelike.rig.mapping.build_mapping`.
    warp_smoothing : float
        Thin-plate-spline regularisation, relative to the squared face size.
    matching : ElementMatching
        How target vertices find their source elements (after both warps).
    lip_labels : ((n_s,), (n_t,)) int8, optional
        The two meshes' lip sides (default: each face's own, computed before the warps).

    Returns
    -------
    ExpressionMapping
        ``scale`` is the Procrustes scale source -> target, ``distance`` is measured between the
        warped surfaces (target units).
    """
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
    if matching.split_lips and lip_labels is None:
        lip_labels = (lip_sides(vs, source_triangles, ls), lip_sides(vt, target_triangles, lt))
    inner = build_mapping(warped_s, source_triangles, mid, warped_t, target_triangles, mid,
                          warp_smoothing=warp_smoothing, matching=matching, lip_labels=lip_labels)
    # inner's blocks are its own (identity) Procrustes; swap in source -> target's rotation and scale.
    weights = _vertex_weights(inner.matrix, inner.scale * _procrustes_rotation(mid, mid), len(vs))
    matrix = sp.kron(weights, s * rot, format="csr")
    return replace(inner, matrix=matrix, scale=float(s))


def _tps_warp(src: np.ndarray, dst: np.ndarray, smoothing: float, points: np.ndarray) -> np.ndarray:
    rbf = RBFInterpolator(src, dst - src, kernel="thin_plate_spline", degree=1, smoothing=smoothing)
    return warp_points(rbf, points)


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
    weight matrix and one 3x3 similarity), the mapping's seams and a compact sub-mesh around them
    (a few % of the target) with its ring neighbourhoods for the TV smoothing, and the fold screen
    and repair (:class:`lifelike.rig.folds.FoldRepair`). Applying it to ``K`` shapes is then one
    sparse product per shape and, per shape, work on the sub-mesh and the screened triangles only.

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
        See :func:`lifelike.rig.mapping.build_mapping` and :class:`lifelike.rig.mapping.ElementMatching`.
        A non-zero ``frame_correction`` needs ``symmetric=False`` (a :class:`lifelike.errors.UsageError`
        otherwise: the symmetric mapping has no local frame correction).
    smoothing_levels, data_weight, iterations :
        See :class:`lifelike.rig.smoothing.TVSmoother`.
    unfold : bool
        Turn back any triangle the displacements fold, by least corner moves
        (:meth:`lifelike.rig.folds.FoldRepair.repair`).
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
        if symmetric and frame_correction:
            # The half-way mapping carries the displacements by the global similarity only; a frame
            # correction asks for the one-sided warp, which must be chosen, not switched to.
            raise UsageError(f"frame_correction={frame_correction} needs symmetric=False: the symmetric "
                             "mapping has no local frame correction", parameters=("frame_correction", "symmetric"))
        self.template = template
        self.target = target
        self.landmarks = target_landmarks68(landmarks, target)
        args = (template.rest.vertices, template.rest.triangles, template.landmarks,
                target.vertices, target.triangles, self.landmarks)
        matching = ElementMatching(restrict_to_regions=restrict_to_regions)
        if symmetric:
            self.mapping: ExpressionMapping = build_symmetric_mapping(*args, warp_smoothing=warp_smoothing,
                                                                      matching=matching)
        else:
            self.mapping = build_mapping(*args, frame_correction=frame_correction, warp_smoothing=warp_smoothing,
                                         matching=matching)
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
        if smooth:
            self._local = _SeamSmoother(self.mapping, template.rest, target, seams_only=seams_only,
                                        levels=smoothing_levels, data_weight=data_weight, iterations=iterations)
        self._repair = None
        if unfold:
            self._repair = FoldRepair(self.mapping.source_triangle, _mapped_points(self.mapping, template.rest),
                                      template.rest, target)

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

        One sparse product (Eqs. (4.5)-(4.6)) per shape, then the TV smoothing of Eq. (4.8) on the
        seam patch and the fold repair, on ``workers`` threads (numpy releases the GIL).
        """
        src = np.asarray(deltas)
        single = src.ndim == 2
        src = src[None] if single else src
        d = self.apply_linear(src) if self._linear is None else self._empty(src)
        repair = self._repair
        folds = source_folds(self.template.rest, src) if repair is not None else None
        grad = source_gradients(self.template.rest, src) if repair is not None else None

        def post(k: int) -> None:
            if self._linear is not None:
                d[k] = self._product(src[k])
            if self._local is not None:
                self._local.smooth(d[k])
            if repair is not None:
                keep = repair.inherited(folds[k]) if self.keep_source_folds else None
                repair.repair(d[k], grad[k], keep, folds[k])

        if self.workers > 1 and d.shape[0] > 1:
            with ThreadPoolExecutor(max_workers=self.workers) as pool:
                list(pool.map(post, range(d.shape[0])))
        else:
            for k in range(d.shape[0]):
                post(k)
        return d[0] if single else d

    def inherited_folds(self, source_delta: np.ndarray, triangles: np.ndarray | None = None) -> np.ndarray:
        """Which target triangles (all, or the given indices) lie over a part of the source that
        this shape folds itself: ``(m_t,)`` or ``(len(triangles),)`` bool."""
        src = self.template.rest
        folded = folded_triangles(src.vertices, src.vertices + np.asarray(source_delta, np.float64), src.triangles)
        t = self.target.triangles if triangles is None else self.target.triangles[triangles]
        return folded[self.mapping.source_triangle][t].any(axis=1)

    def new_folds(self, source_delta: np.ndarray, target_delta: np.ndarray) -> int:
        """Target triangles that ``target_delta`` folds where the source shape folds nothing."""
        t = self.target.triangles
        v = self.target.vertices
        flipped = folded_triangles(v, v + np.asarray(target_delta, np.float64), t, grow=False)
        return int(np.count_nonzero(flipped & ~self.inherited_folds(source_delta)))

    def rig(self) -> Rig:
        """All the template's blendshapes on the target."""
        return Rig(rest=self.target, names=self.template.names, deltas=self.transfer(self.template.deltas))


class _SeamSmoother:
    """The TV smoothing of Eq. (4.8) on the mapping's seams, prepared once per target.

    Transferred displacements can only be rough where the mapping tears (:func:`mapping_seams`);
    everywhere else they are the source's own smooth field. So the smoothing runs on a compact copy
    of the seams and ``levels`` rings around them (a few % of the target).
    """

    def __init__(self, mapping: ExpressionMapping, source: Mesh, target: Mesh, *, seams_only: bool,
                 levels: int, data_weight: float, iterations: int):
        t = target.triangles
        adjacency = vertex_adjacency(t, target.n_vertices)
        seams = mapping_seams(mapping, source, target) if seams_only else np.ones(target.n_vertices, bool)
        inside = seams
        for _ in range(levels + 1):
            inside = inside | (adjacency @ inside.astype(np.float32) > 0)
        tri = np.flatnonzero(inside[t].all(axis=1))
        self.vertices = np.flatnonzero(inside)
        local = np.full(target.n_vertices, -1, np.int64)
        local[self.vertices] = np.arange(self.vertices.size)
        fixed = local[mapping.landmark_vertices]
        self.smoother = TVSmoother(local[t[tri]], self.vertices.size, levels=levels, data_weight=data_weight,
                                   iterations=iterations, fixed=fixed[fixed >= 0], region=seams[self.vertices])

    def smooth(self, delta: np.ndarray) -> None:
        """Smooth one shape's target displacements ``(N_t, 3)`` in place."""
        if self.vertices.size:
            d = delta[self.vertices].astype(np.float64)
            if d.any():
                self.smoother.smooth_inplace(d)
                delta[self.vertices] = d


def transfer_expressions(template: Template, target: Mesh, landmarks=None, *, smooth: bool = True,
                         unfold: bool = True) -> Rig:
    """One-shot: the template's blendshapes transferred to ``target``.

    ``smooth`` and ``unfold`` as for :class:`ExpressionTransfer`; build one for its other settings
    (or to transfer more shapes to the same target later).
    """
    return ExpressionTransfer(template, target, landmarks, smooth=smooth, unfold=unfold).rig()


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
