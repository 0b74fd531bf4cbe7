"""The wrapped head's blendshapes and hair.

The wrapped head has the template's topology, so every template blendshape is carried vertex by
vertex. Its new shape is corrected as chapter 4's mapping corrects a transferred displacement
(section 4.5.2, the frame change ``epsilon(T)`` of Eq. (4.5)), here per vertex because the
correspondence is the identity: ``d_T(i) = J_i s R d_S(i)``, where ``s R`` is the similarity of
the wrap and ``J_i`` the local deformation gradient of the non-rigid part (least squares over the
vertex's one-ring edges, regularised toward the identity), so a wider mouth gets a wider smile.
Helpers (eyes, teeth, tongue) move rigidly in the wrap and keep ``J = I``. Hair strands are
re-rooted on the wrapped skin (:func:`lifelike.rig.hair.attach_roots`) and follow the shapes by
Eq. (5.1) (:func:`lifelike.rig.hair.strand_morph_targets`).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from lifelike.head.template import HeadTemplate
from lifelike.head.wrap import WrapResult, deformation_gradients, welded
from lifelike.rig.hair import attach_roots, strand_morph_targets
from lifelike.types import Mesh, Strands

__all__ = ["head_deltas", "wrap_jacobians", "reroot_strands"]

logger = logging.getLogger(__name__)


def wrap_jacobians(template: HeadTemplate, wrap: WrapResult, regularise: float = 0.05) -> np.ndarray:
    """(N, 3, 3) deformation gradient of the non-rigid wrap at each vertex (identity on helpers).

    ``J = argmin sum_e |J e - e'|^2 + mu |J - I|^2`` over the welded one-ring edges ``e`` (aligned
    template) and ``e'`` (wrapped); ``mu`` is ``regularise`` times the vertex's summed squared edge
    length, which fixes the direction along the normal that the edges leave free.
    """
    rest = welded(template, wrap.aligned)
    moved = welded(template, wrap.mesh.vertices)
    jac = deformation_gradients(rest, moved, template.weld[template.mesh.triangles], regularise)
    part = np.zeros(template.n_welded, np.int64)
    part[template.weld] = template.part
    jac[part != 0] = np.eye(3)
    return jac[template.weld]


def head_deltas(template: HeadTemplate, wrap: WrapResult, *, correct: bool = True) -> np.ndarray:
    """(K, N, 3) float32 image-space blendshape offsets of the wrapped head (module docstring)."""
    d = wrap.scale * np.einsum("ij,knj->kni", wrap.rotation, template.deltas.astype(np.float64))
    if correct:
        d = np.einsum("nij,knj->kni", wrap_jacobians(template, wrap), d)
    return d.astype(np.float32)


def reroot_strands(skin: Mesh, strands: Strands, deltas: np.ndarray,
                   posed: np.ndarray | None = None) -> tuple[Strands, np.ndarray]:
    """Strands rooted on the wrapped skin and their Eq. (5.1) offsets ``(K, P, 3)`` for its shapes.

    ``posed`` (the skin's vertices in the photo's mouth pose, :attr:`WrapResult.posed`) is where
    the strands grew: the roots are found on it and each strand moves with its root to the
    neutral skin (a beard follows the jaw as it closes).
    """
    starts = np.concatenate([[0], np.cumsum(strands.counts)[:-1]]).astype(np.int64)
    where = skin if posed is None else Mesh(posed, skin.triangles)
    triangle, bary = attach_roots(where, strands.points[starts])
    if posed is not None:
        change = skin.vertices - posed
        move = np.einsum("sj,sjd->sd", bary, change[skin.triangles[triangle]])
        strands = replace(strands, points=strands.points + np.repeat(move, strands.counts, axis=0))
    rooted = replace(strands, root_triangle=triangle, root_barycentric=bary)
    return rooted, strand_morph_targets(skin, rooted, deltas)
