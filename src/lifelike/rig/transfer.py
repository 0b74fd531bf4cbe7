"""Expression transfer onto a target mesh (section 4.6): ``v(alpha) = v(0) + d(alpha)``, Eq. (4.7).

:class:`ExpressionTransfer` builds the mapping (:func:`lifelike.rig.mapping.build_mapping`) and the
smoother (:class:`lifelike.rig.smoothing.TVSmoother`) once for a template/target pair and then
transfers any number of blendshapes (60 ARKit shapes, or every frame of a video);
:func:`transfer_expressions` is the one-shot wrapper that returns a :class:`Rig`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lifelike.errors import TemplateError
from lifelike.face.landmarks import IBUG68
from lifelike.rig.mapping import ExpressionMapping, build_mapping
from lifelike.rig.smoothing import TVSmoother
from lifelike.rig.templates import Template
from lifelike.types import Landmarks, Mesh

__all__ = ["Rig", "ExpressionTransfer", "transfer_expressions", "target_landmarks68", "write_expression_objs"]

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
    """

    def __init__(self, template: Template, target: Mesh, landmarks=None, *, smooth: bool = True,
                 frame_correction: float = 0.0, warp_smoothing: float = 1e-3, restrict_to_regions: bool = True,
                 smoothing_levels: int = 2, data_weight: float = 4.0, iterations: int = 3):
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
        self.smoother = None
        if smooth:
            self.smoother = TVSmoother(target.triangles, target.n_vertices, levels=smoothing_levels,
                                       data_weight=data_weight, iterations=iterations,
                                       fixed=self.mapping.landmark_vertices)

    def transfer(self, deltas: np.ndarray) -> np.ndarray:
        """Target displacements ``(K, N_t, 3) float32`` for source displacements ``(K, N_s, 3)``."""
        d = self.mapping.apply(deltas)
        if self.smoother is not None:
            d = self.smoother.smooth(d)
        return d.astype(np.float32)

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
