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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lifelike.errors import TemplateError
from lifelike.face.landmarks import IBUG68
from lifelike.rig.mapping import ExpressionMapping, build_mapping
from lifelike.rig.geometry import vertex_adjacency
from lifelike.rig.smoothing import TVSmoother, _incidence, unfold
from lifelike.rig.templates import Template
from lifelike.types import Landmarks, Mesh

__all__ = ["Rig", "ExpressionTransfer", "mapping_seams", "transfer_expressions", "target_landmarks68", "write_expression_objs"]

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


def mapping_seams(mapping: ExpressionMapping, source: Mesh, target: Mesh, stretch: float = 3.0) -> np.ndarray:
    """Target vertices ``(n_t,) bool`` on an edge whose two ends land far apart on the source.

    An edge is a seam when its mapped source points are more than ``stretch`` times farther apart
    (after the Procrustes scale) than its ends on the target: a super-triangle border, a lip line
    that the target bridges, a hole of the source. Only there can the transferred field tear.
    """
    tri = source.triangles[mapping.source_triangle]
    p = np.einsum("kj,kjc->kc", mapping.barycentric, source.vertices[tri]) * mapping.scale
    t = target.triangles
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    lt = np.linalg.norm(target.vertices[e[:, 0]] - target.vertices[e[:, 1]], axis=1)
    ls = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    seam = ls > stretch * np.maximum(lt, 1e-12 * mapping.face_size)
    out = np.zeros(target.n_vertices, bool)
    out[e[seam].ravel()] = True
    return out


class ExpressionTransfer:
    """Precompute-once transfer of a template's blendshapes to one target mesh.

    Parameters
    ----------
    template : Template
        Must carry landmarks.
    target : Mesh
    landmarks : Landmarks or (68, 3) / (478, 3) array, optional
        The target's landmarks (default: found on the mesh, see :func:`target_landmarks68`).
    smooth : bool
        Apply the TV smoothing of Eq. (4.8) to the transferred displacements.
    frame_correction, warp_smoothing, restrict_to_regions :
        See :func:`lifelike.rig.mapping.build_mapping`.
    smoothing_levels, data_weight, iterations :
        See :class:`lifelike.rig.smoothing.TVSmoother`.
    unfold : bool
        Relax the displacements around any triangle they fold (:func:`lifelike.rig.smoothing.unfold`).
    workers : int, optional
        Threads for the per-shape smoothing and unfolding (default: the CPUs, at most 8).
    seams_only : bool
        Smooth only around the mapping's seams (:func:`mapping_seams`), which is where transferred
        displacements can be rough; the rest of the field is the source's own, already smooth.
    """

    def __init__(self, template: Template, target: Mesh, landmarks=None, *, smooth: bool = True,
                 frame_correction: float = 0.0, warp_smoothing: float = 1e-3, restrict_to_regions: bool = True,
                 smoothing_levels: int = 2, data_weight: float = 1.0, iterations: int = 2,
                 seams_only: bool = True, unfold: bool = True, workers: int | None = None):
        if template.landmarks is None:
            raise TemplateError(f"{template.source}: the template has no landmarks; build it with template_landmarks")
        self.template = template
        self.target = target
        self.landmarks = target_landmarks68(landmarks, target)
        self.mapping: ExpressionMapping = build_mapping(
            template.rest.vertices, template.rest.triangles, template.landmarks,
            target.vertices, target.triangles, self.landmarks,
            frame_correction=frame_correction, warp_smoothing=warp_smoothing,
            restrict_to_regions=restrict_to_regions,
        )
        self.unfold = unfold
        self.workers = int(workers) if workers else min(8, os.cpu_count() or 1)
        self._fold_cache = None
        self.smoother = None
        if smooth:
            seams = mapping_seams(self.mapping, template.rest, target) if seams_only else None
            self.smoother = TVSmoother(target.triangles, target.n_vertices, levels=smoothing_levels,
                                       data_weight=data_weight, iterations=iterations,
                                       fixed=self.mapping.landmark_vertices, region=seams)

    def transfer(self, deltas: np.ndarray) -> np.ndarray:
        """Target displacements ``(K, N_t, 3) float32`` for source displacements ``(K, N_s, 3)``.

        One sparse product (Eqs. (4.5)-(4.6)) for all shapes, then per shape the TV smoothing of
        Eq. (4.8) and the unfolding, on ``workers`` threads (numpy releases the GIL).
        """
        d = self.mapping.apply(deltas)
        single = d.ndim == 2
        d = d[None] if single else d
        src_deltas = np.asarray(deltas, np.float64).reshape((-1,) + self.template.rest.vertices.shape)
        if self.unfold and self._fold_cache is None:
            t, v = self.target.triangles, self.target.vertices
            adj = self.smoother.adjacency if self.smoother is not None else vertex_adjacency(t, len(v))
            # Folds come from where the mapping tears: test the triangles within 3 rings of a seam.
            near = mapping_seams(self.mapping, self.template.rest, self.target)
            for _ in range(3):
                near |= adj @ near.astype(np.float32) > 0
            self._fold_cache = (np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), _incidence(t, len(v)), adj,
                                np.flatnonzero(near[t].any(axis=1)))

        def post(k: int) -> None:
            if self.smoother is not None:
                self.smoother.smooth_inplace(d[k])
            if self.unfold:
                n0, inc, adj, watch = self._fold_cache
                # Folds the source has itself (a lip rolling over) are the expression: keep them.
                allowed = self.inherited_folds(src_deltas[k], watch)
                d[k], left = unfold(self.target.vertices, d[k], self.target.triangles, adj, allowed=allowed,
                                    rest_normals=n0, incidence=inc, watch=watch)
                if left:
                    logger.debug("blendshape %d: %d folded triangles left after unfolding", k, left)

        if self.workers > 1 and d.shape[0] > 1:
            with ThreadPoolExecutor(max_workers=self.workers) as pool:
                list(pool.map(post, range(d.shape[0])))
        else:
            for k in range(d.shape[0]):
                post(k)
        d = d.astype(np.float32)
        return d[0] if single else d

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
