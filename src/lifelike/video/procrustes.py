"""Procrustes alignment, batched over frames: 3D-3D similarity and 3D-2D weak perspective.

Both are used by the neutral-frame selection (4.4: "Procrustes analysis of every frame against a 2D
model extracted from our source S_S(0)"), by the metric refinement of the factorisation, and by the
performance capture (rigid alignment of each frame to the neutral one). Convention: points are
rows, ``Y ~ s X R^T + t``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["similarity_procrustes", "weak_perspective_fit", "procrustes_error"]


def _weights(x: np.ndarray, weights) -> np.ndarray:
    f, m = x.shape[:2]
    w = np.ones((f, m)) if weights is None else np.broadcast_to(np.asarray(weights, dtype=np.float64), (f, m)).copy()
    w[~np.isfinite(x).all(axis=2)] = 0.0
    return w


def similarity_procrustes(source: np.ndarray, target: np.ndarray, weights=None, *, scale: bool = True):
    """Best similarity ``target ~ s source R^T + t`` per frame (Umeyama), proper rotations only.

    Parameters
    ----------
    source : (m, 3) or (f, m, 3) float
    target : (f, m, 3) float
        NaN rows are ignored.
    weights : (f, m) or (m,) float, optional
    scale : bool
        Fit ``s`` (else ``s = 1``).

    Returns
    -------
    rotations : (f, 3, 3) float64
    scales : (f,) float64
    translations : (f, 3) float64
    """
    target = np.asarray(target, dtype=np.float64)
    source = np.broadcast_to(np.asarray(source, dtype=np.float64), target.shape)
    w = _weights(target, weights) * np.isfinite(source).all(axis=2)
    tgt = np.where(w[..., None] > 0, target, 0.0)
    src = np.where(w[..., None] > 0, source, 0.0)
    wsum = np.maximum(w.sum(axis=1), 1e-12)[:, None]
    mu_s = np.einsum("fm,fmk->fk", w, src) / wsum
    mu_t = np.einsum("fm,fmk->fk", w, tgt) / wsum
    xs = src - mu_s[:, None]
    xt = tgt - mu_t[:, None]
    h = np.einsum("fm,fmi,fmj->fij", w, xs, xt)
    u, sv, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    d[d == 0] = 1.0
    sv[:, 2] *= d
    u[:, :, 2] *= d[:, None]
    rot = np.transpose(u @ vt, (0, 2, 1))
    if scale:
        s = sv.sum(axis=1) / np.maximum(np.einsum("fm,fmk,fmk->f", w, xs, xs), 1e-300)
    else:
        s = np.ones(target.shape[0])
    t = mu_t - s[:, None] * np.einsum("fij,fj->fi", rot, mu_s)
    return rot, s, t


def weak_perspective_fit(shape: np.ndarray, points2d: np.ndarray, weights=None, *, iterations: int = 12):
    """Best scaled-orthographic camera ``x ~ s X R[:2]^T + t`` of a 3D shape per frame.

    The 2D fit over a rotation has no closed form; we majorise it: complete each 2D point with the
    depth the current pose predicts, solve the 3D similarity Procrustes problem, repeat. Each step
    cannot increase the 2D error; initialised from the affine least-squares camera projected onto
    the nearest scaled orthonormal pair of rows.

    Parameters
    ----------
    shape : (m, 3) or (f, m, 3) float
        The 3D model (e.g. the template's rest landmarks), or one per frame.
    points2d : (f, m, 2) float
        Observed image points; NaN where missing.
    weights : (f, m) or (m,) float, optional
    iterations : int

    Returns
    -------
    rotations : (f, 3, 3) float64
        Proper rotations; row 2 is the viewing direction of the model.
    scales : (f,) float64
    translations : (f, 2) float64
    rms : (f,) float64
        Weighted RMS 2D residual per frame, in the units of ``points2d``.
    """
    x = np.asarray(points2d, dtype=np.float64)
    X = np.asarray(shape, dtype=np.float64)
    w = _weights(x, weights)
    xz = np.where(w[..., None] > 0, x, 0.0)
    wsum = np.maximum(w.sum(axis=1), 1e-12)
    mu_x = np.einsum("fm,fmk->fk", w, xz) / wsum[:, None]
    X = np.broadcast_to(X, x.shape[:2] + (3,))
    mu_X = np.einsum("fm,fmk->fk", w, X) / wsum[:, None]
    xc = xz - mu_x[:, None]
    Xc = X - mu_X[:, None]
    # Affine start: M (3x2) from weighted normal equations, then the nearest s * orthonormal pair.
    a = np.einsum("fm,fmi,fmj->fij", w, Xc, Xc) + 1e-9 * np.eye(3)
    b = np.einsum("fm,fmi,fmj->fij", w, Xc, xc)
    m = np.linalg.solve(a, b)
    u, sv, vt = np.linalg.svd(m, full_matrices=False)
    r2 = np.transpose(u @ vt, (0, 2, 1))  # (f, 2, 3) rows of the rotation
    s = sv.mean(axis=1)
    rot = np.concatenate([r2, np.cross(r2[:, 0], r2[:, 1])[:, None]], axis=1)
    for _ in range(iterations):
        z = s[:, None] * np.einsum("fmk,fk->fm", Xc, rot[:, 2])
        target = np.concatenate([xc, z[..., None]], axis=2)
        rot, s, _ = similarity_procrustes(Xc, target, w)
    t = mu_x - s[:, None] * np.einsum("fij,fj->fi", rot[:, :2], mu_X)
    pred = s[:, None, None] * np.einsum("fmk,fik->fmi", X, rot[:, :2]) + t[:, None]
    res = np.where(w[..., None] > 0, x - pred, 0.0)
    rms = np.sqrt(np.einsum("fm,fmk,fmk->f", w, res, res) / wsum)
    return rot, s, t, rms


def procrustes_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Mean point distance after the best similarity, as a fraction of the truth's size.

    Size = diagonal of the truth's bounding box (the project's "face size").

    Parameters
    ----------
    estimate, truth : (n, 3) float
    """
    rot, s, t = similarity_procrustes(estimate, np.asarray(truth, dtype=np.float64)[None])
    aligned = s[0] * estimate @ rot[0].T + t[0]
    size = np.linalg.norm(np.ptp(truth, axis=0))
    return float(np.linalg.norm(aligned - truth, axis=1).mean() / size)
