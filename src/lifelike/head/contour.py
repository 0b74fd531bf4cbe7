"""The jaw contour's landmarks as silhouette points (landmark marching).

A 2D detector's jaw-contour landmarks (iBUG 0-16) are not points of the skin: they are where the
face's outline is in the photo, so on a turned head they slide over the surface with the view
(the far cheek's outline moves toward the nose, the near jaw's under the jaw). Pulling, or
measuring, a fixed template vertex there is wrong once the head turns. As in the landmark
marching of Zhu et al. (2015, "High-fidelity pose and expression normalization", the 3DDFA fit),
each contour landmark gets a fixed line of candidate points on the template (its cross-section
by the plane through the landmark across the contour), and in a given view the landmark is the
candidate that lies furthest out along the photo's contour normal: the line's point on the
head's occluding contour (thesis Sec. 4.2's landmark correspondence, made view-dependent).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from lifelike.head.template import HeadTemplate
from lifelike.vectors import unit_rows

__all__ = ["CONTOUR", "ContourLines", "contour_lines", "contour_normals"]

CONTOUR = tuple(range(17))


@dataclass(frozen=True)
class ContourLines:
    """Candidate points of the contour landmarks: ``points`` (c, n) sparse rows (two weights on a
    template edge each) over the template's vertices, ``landmark`` (c,) the contour landmark
    (index into ``CONTOUR``) each belongs to."""

    points: sp.csr_matrix
    landmark: np.ndarray

    def welded(self, weld: np.ndarray, n_welded: int) -> "ContourLines":
        """The same lines over the welded vertices (``weld`` maps each vertex to its welded one)."""
        coo = self.points.tocoo()
        points = sp.csr_matrix((coo.data, (coo.row, weld[coo.col])), shape=(self.points.shape[0], n_welded))
        return ContourLines(points=points, landmark=self.landmark)

    def march(self, vertices: np.ndarray, normals2d: np.ndarray) -> sp.csr_matrix:
        """(17, n) rows of the chosen candidate per contour landmark: the one furthest out along
        ``normals2d`` (17, 2), the image-plane contour normals, on ``vertices`` (n, >= 2)."""
        candidates = self.points @ vertices[:, :2]
        score = np.einsum("cd,cd->c", candidates, normals2d[self.landmark])
        order = np.lexsort((-score, self.landmark))
        first = np.r_[True, self.landmark[order][1:] != self.landmark[order][:-1]]
        chosen = order[first]
        return self.points[chosen[np.argsort(self.landmark[chosen])]]


def contour_normals(points68: np.ndarray) -> np.ndarray:
    """(17, 2) outward unit normals of the 2D jaw contour (0-16, image rows down) at each
    landmark: the contour's tangent (central differences, one-sided at the ends) turned a quarter
    turn to the face's outside (the contour runs from the image's left temple down over the chin:
    not from a centroid, which a turned head's far cheek can lie beyond)."""
    tangent = np.gradient(points68[list(CONTOUR), :2], axis=0)
    return unit_rows(np.stack([-tangent[:, 1], tangent[:, 0]], axis=1))


def contour_lines(template: HeadTemplate, reach: float = 0.02, behind: float = 0.015) -> ContourLines:
    """The template's candidate lines (:class:`ContourLines`): the skin's cross-section by the
    plane through each contour landmark that holds the depth axis and the frontal contour's normal
    (its normal is the frontal contour's tangent), kept within ``reach`` (template units, metres) of
    the landmark and no more than ``behind`` behind it (the ear and the back of the head are out)."""
    vertices = template.mesh.vertices
    skin = template.skin_triangles
    edges = np.unique(np.sort(np.concatenate([skin[:, [0, 1]], skin[:, [1, 2]], skin[:, [2, 0]]]), axis=1), axis=0)
    frontal = np.c_[template.landmarks[:, 0], -template.landmarks[:, 1]]  # template Y up -> image rows down
    normals = contour_normals(frontal)
    normals[:, 1] *= -1
    rows, cols, weights, owner = [], [], [], []
    count = 0
    for k, lm in enumerate(CONTOUR):
        origin = template.landmarks[lm]
        tangent = np.array([-normals[k, 1], normals[k, 0], 0.0])
        d = (vertices - origin) @ tangent
        di, dj = d[edges[:, 0]], d[edges[:, 1]]
        cross = (di * dj <= 0) & (di != dj)
        a = di[cross] / (di[cross] - dj[cross])
        i, j = edges[cross, 0], edges[cross, 1]
        point = vertices[i] + a[:, None] * (vertices[j] - vertices[i])
        keep = (np.linalg.norm(point - origin, axis=1) <= reach) & (point[:, 2] >= origin[2] - behind)
        n = int(keep.sum())
        rows.append(np.repeat(np.arange(count, count + n), 2))
        cols.append(np.stack([i[keep], j[keep]], axis=1).ravel())
        weights.append(np.stack([1 - a[keep], a[keep]], axis=1).ravel())
        owner.append(np.full(n, k))
        count += n
    points = sp.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(count, len(vertices)))
    return ContourLines(points=points, landmark=np.concatenate(owner))
