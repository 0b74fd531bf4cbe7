"""The template's own shapes posed to the photo, and taken off again (the head wrap's pose).

* :func:`fit_pose`: blendshape weights of the template fitted to the photo's landmarks (the lids
  always, an open mouth's lips and chin), alternated with the similarity of Algorithm 3
  (:func:`similarity`, which leaves the lids and inner lips to the pose);
* :func:`unpose`: the neutral head from a wrap of the posed template, by deformation transfer
  (the per-vertex deformation gradients, :func:`deformation_gradients`, cf. Eq. (4.5)).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from lifelike.head.contour import CONTOUR, ContourLines, contour_normals
from lifelike.head.template import HeadTemplate
from lifelike.rig.geometry import similarity_procrustes

__all__ = ["LIDS", "MARGIN_ROWS", "MOUTH_ROWS", "deformation_gradients", "fit_points", "fit_pose",
           "marched_similarity", "similarity", "spatial_smooth", "unpose"]


LIDS = (37, 38, 40, 41, 43, 44, 46, 47)
MOUTH_ROWS = tuple(range(48, 68)) + tuple(range(6, 11))
MARGIN_ROWS = LIDS + tuple(range(60, 68))


def fit_points(template: HeadTemplate) -> tuple[np.ndarray, np.ndarray]:
    """(68,) triangles and (68, 3) barycentrics of the points the pose is fitted on: the
    landmarks, with the lids and inner lips at their margins (``HeadTemplate.margin_triangle``)."""
    tri, bary = template.landmark_triangle.copy(), template.landmark_barycentric.copy()
    rows = list(MARGIN_ROWS)
    tri[rows], bary[rows] = template.margin_triangle[rows], template.margin_barycentric[rows]
    return tri, bary


def similarity(points68: np.ndarray, target68: np.ndarray):
    """Umeyama of the template's landmarks onto the photo's (Algorithm 3) over all but the lids
    and inner lips: how open the eyes and the mouth are is the pose's to fit, not the similarity's
    (with them the brows of an ICT face stretched 2.6x)."""
    keep = np.setdiff1d(np.arange(68), MARGIN_ROWS)
    return similarity_procrustes(points68[keep], target68[keep])


def marched_similarity(template: HeadTemplate, points68: np.ndarray, vertices: np.ndarray, target68: np.ndarray,
                       lines: ContourLines | None, rounds: int = 3):
    """:func:`similarity` with the jaw contour's template points marched to the silhouette of the
    head ``vertices`` (template space) in the photo's view, alternated ``rounds`` times with it
    (the landmark marching of :mod:`lifelike.head.contour`): on a turned head the photo's contour
    is the outline, which a fixed jaw vertex is not. Returns ``s, rot, t`` and the (68, 3) points."""
    points = points68.copy()
    s, rot, t = similarity(points, target68)
    if lines is None:
        return s, rot, t, points
    normals = contour_normals(target68)
    jaw = list(CONTOUR)
    target = target68.copy()
    for _ in range(rounds):
        points[jaw] = lines.march(s * vertices @ rot.T + t, normals) @ vertices
        # the outline's depth is not the photo's: the jaw's targets take the marched points' own
        target[jaw, 2] = (s * points[jaw] @ rot.T + t)[:, 2]
        s, rot, t = similarity(points, target)
    return s, rot, t, points


def fit_pose(template: HeadTemplate, target68: np.ndarray, units: tuple[str, ...], rows: tuple[int, ...],
             rounds: int = 3, ridge: float = 0.05, lines: ContourLines | None = None):
    """Pose the template to the photo: blendshape weights in [0, 1] and the similarity.

    Alternates Umeyama (:func:`similarity_procrustes`) of the posed template's 68 landmarks onto
    ``target68`` with a bounded linear least-squares fit (:func:`scipy.optimize.lsq_linear`) of
    the weights to the image-plane residual of the landmarks ``rows`` (the mouth 48-67 and chin
    6-10 for an open mouth, the lids for the eyes), with a ridge ``ridge * mean(diag(A^T A))``
    toward 0. The lids and inner lips are fitted at their margins (:func:`fit_points`): the
    landmarks the similarity uses sit behind them, on the socket's back wall and in the mouth.

    Returns
    -------
    weights : (k,) float64
    offsets : (N, 3) float64
        ``sum_k w_k delta_k`` in template space (metres, Y up).
    s, rot, t :
        The similarity of the posed template onto the photo.
    """
    index = [template.names.index(u) for u in units if u in template.names]
    deltas = template.deltas[index].astype(np.float64)
    fit_tri, fit_bary = fit_points(template)
    corners = template.mesh.triangles[fit_tri]
    fit_rest = np.einsum("lj,ljd->ld", fit_bary, template.mesh.vertices[corners])
    fit_deltas = np.einsum("lj,kljd->kld", fit_bary, deltas[:, corners])  # (k, 68, 3)
    rows = list(rows)
    weights = np.zeros(len(index))
    for _ in range(rounds):
        offsets = np.einsum("k,knd->nd", weights, deltas)
        s, rot, t, points = marched_similarity(template, fit_rest + np.einsum("k,kld->ld", weights, fit_deltas),
                                               template.mesh.vertices + offsets, target68, lines, rounds=1)
        if lines is not None:  # the marched jaw's template points, and what the shapes move them by
            fit_rest[list(CONTOUR)] = points[list(CONTOUR)] - np.einsum("k,kld->ld", weights, fit_deltas)[list(CONTOUR)]
        base = s * fit_rest[rows] @ rot.T + t
        a = (s * np.einsum("kld,ed->kle", fit_deltas[:, rows], rot))[..., :2].reshape(len(index), -1).T
        b = (target68[rows] - base)[:, :2].ravel()
        lam = np.sqrt(ridge * np.mean(np.sum(a * a, axis=0)))
        weights = lsq_linear(np.vstack([a, lam * np.eye(len(index))]), np.r_[b, np.zeros(len(index))],
                             bounds=(0.0, 1.0)).x
    offsets = np.einsum("k,knd->nd", weights, deltas)
    s, rot, t, _ = marched_similarity(template, fit_rest + np.einsum("k,kld->ld", weights, fit_deltas),
                                      template.mesh.vertices + offsets, target68, lines, rounds=3)
    return weights, offsets, s, rot, t


def spatial_smooth(rest: np.ndarray, disp: np.ndarray, active: np.ndarray, radius: float) -> np.ndarray:
    """Gaussian average of ``disp`` over the *3D* neighbourhood (``radius`` = 2 sigma) of each vertex.

    The bending energy is smooth along the mesh graph; where two layers are close in space but far
    apart on the graph (an eyelid over its socket, the lips' inner rolls) a graph-smooth field can
    still differ between them and fold one through the other. A spatial average cannot.
    """
    idx = np.flatnonzero(active)
    tree = cKDTree(rest[idx])
    pairs = tree.sparse_distance_matrix(tree, radius, output_type="coo_matrix")
    weight = np.exp(-2.0 * (pairs.data / radius) ** 2)
    kernel = sp.csr_matrix((weight, (pairs.row, pairs.col)), shape=(idx.size, idx.size)) + sp.identity(idx.size)
    norm = np.asarray(kernel.sum(axis=1)).ravel()
    out = disp.copy()
    out[idx] = (kernel @ disp[idx]) / norm[:, None]
    return out


def deformation_gradients(rest: np.ndarray, moved: np.ndarray, triangles: np.ndarray, regularise: float = 0.05) -> np.ndarray:
    """(n, 3, 3) deformation gradient of ``rest -> moved`` at each vertex.

    ``J = argmin sum_e |J e - e'|^2 + mu |J - I|^2`` over the vertex's one-ring edges ``e`` (rest)
    and ``e'`` (moved); ``mu`` is ``regularise`` times the vertex's summed squared edge length,
    which fixes the direction along the normal that the edges leave free.
    """
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    both = np.concatenate([edges, edges[:, ::-1]])
    e = rest[both[:, 1]] - rest[both[:, 0]]
    f = moved[both[:, 1]] - moved[both[:, 0]]
    n = len(rest)
    ring = sp.csr_matrix((np.ones(len(both)), (both[:, 0], np.arange(len(both)))), shape=(n, len(both)))
    ee = (ring @ (e[:, :, None] * e[:, None, :]).reshape(-1, 9)).reshape(n, 3, 3)
    fe = (ring @ (f[:, :, None] * e[:, None, :]).reshape(-1, 9)).reshape(n, 3, 3)
    mu = regularise * np.trace(ee, axis1=1, axis2=2)[:, None, None] * np.eye(3) + 1e-12 * np.eye(3)
    return (fe + mu) @ _inverse3(ee + mu)


def _inverse3(m: np.ndarray) -> np.ndarray:
    """(n, 3, 3) inverses by the adjugate: no LAPACK call, whose thread pool cost more wall time
    than the inversion (one batch of small matrices: 0.5 s against 10 ms on one thread)."""
    a, b, c = m[:, 0], m[:, 1], m[:, 2]
    adj = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=2)  # columns: row cross products
    det = np.einsum("ij,ij->i", a, adj[:, :, 0])
    return adj / det[:, None, None]


def unpose(rest: np.ndarray, posed: np.ndarray, neutral_rest: np.ndarray, skin: np.ndarray, triangles: np.ndarray,
            radius: float, anchor: float = 1e-3) -> np.ndarray:
    """(n, 3) the neutral head: the wrap's deformation of the posed template moved onto the
    neutral one (deformation transfer).

    ``J`` is the deformation gradient of ``rest -> posed`` (posed template to posed wrap,
    :func:`deformation_gradients`, averaged over ``radius``); the neutral ``X`` minimises
    ``sum_edges |X_j - X_i - J_ij (N_j - N_i)|^2 + anchor |X - (posed - rest + N)|^2`` with ``N`` the
    neutral template and ``J_ij`` the mean of the edge's two gradients. Subtracting the pose
    instead would leave the wrap's squeeze of the open lips on the closed ones (UV stretch 5x
    under the nose of an open smile; the transfer keeps the posed wrap's 1.9x). Helpers move
    rigidly: their raw un-posed place.
    """
    jac = deformation_gradients(rest, posed, triangles)
    if radius > 0:
        jac = spatial_smooth(rest, jac.reshape(-1, 9), skin, radius).reshape(-1, 3, 3)
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    i, j = edges[:, 0], edges[:, 1]
    n = len(rest)
    rows = np.arange(len(i))
    grad = sp.csr_matrix((np.r_[-np.ones(len(i)), np.ones(len(i))], (np.r_[rows, rows], np.r_[i, j])), shape=(len(i), n))
    target = np.einsum("eab,eb->ea", 0.5 * (jac[i] + jac[j]), neutral_rest[j] - neutral_rest[i])
    raw = posed - rest + neutral_rest
    weight = np.where(skin, anchor, 1e6)  # helpers stay where the raw un-posing puts them
    solve = splu((grad.T @ grad + sp.diags(weight)).tocsc()).solve
    return np.stack([solve(grad.T @ target[:, k] + weight * raw[:, k]) for k in range(3)], axis=1)
