"""Rigid factorisation of a measurement matrix with missing entries (thesis 4.4, ref. [79]).

Tomasi-Kanade: under a scaled-orthographic camera, ``W (2f x n) = M (2f x 3) S (3 x n) + t 1^T``.
With missing tracks the SVD no longer applies, so the affine factors are found by weighted
alternating least squares: given the cameras, each point's 3D position is a 3x3 solve; given the
points, each frame's 2x4 camera is a 4x4 solve; every normal matrix of all points (or frames) comes
from one matrix product with the weight matrix, so an iteration costs a few ``f x n`` products.
Then the metric upgrade: the symmetric ``L = Q Q^T`` with ``a_i L a_i = b_i L b_i`` and
``a_i L b_i = 0`` for every frame's camera rows ``a_i, b_i`` (linear in the 6 entries of L),
``M <- M Q``, ``S <- Q^-1 S``. Optional robust passes reweight entries by a Huber rule so that
residual non-rigid motion (talking, mild smiles) and bad flow weigh less.

Layout of ``W``: row ``2i`` holds the x of frame ``i``, row ``2i + 1`` its y.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = ["Factorization", "factorize", "measurement_matrix"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Factorization:
    """Result of :func:`factorize`.

    Attributes
    ----------
    shape : (n, 3) float64
        The rigid 3D shape, metric up to one global rotation and a depth reflection (the Necker
        ambiguity of orthographic views: ``shape * (1, 1, -1)`` explains the data equally well).
    rotations : (f, 3, 3) float64
        Proper rotation of each frame: ``x_ij ~ s_i R_i[:2] S_j + t_i``.
    scales : (f,) float64
    translations : (f, 2) float64
    rms : float
        RMS image residual over the observed entries (input units).
    weights : (f, n) float64
        Final per-entry weights (0 = missing; < 1 = down-weighted by the robust passes).
    """

    shape: np.ndarray
    rotations: np.ndarray
    scales: np.ndarray
    translations: np.ndarray
    rms: float
    weights: np.ndarray

    def project(self) -> np.ndarray:
        """``(f, n, 2)`` the image points the factorisation predicts."""
        proj = np.einsum("fij,nj->fni", self.rotations[:, :2], self.shape)
        return self.scales[:, None, None] * proj + self.translations[:, None]


def measurement_matrix(points: np.ndarray) -> np.ndarray:
    """``(f, n, 2)`` tracks -> ``W (2f, n)`` (rows x_0, y_0, x_1, ...; NaN where missing)."""
    f, n = points.shape[:2]
    return np.transpose(np.asarray(points[..., :2], dtype=np.float64), (0, 2, 1)).reshape(2 * f, n)


def _solve_points(wx, wy, c, p, t):
    """Per point: (sum_i c_ij P_i^T P_i) S_j = sum_i c_ij P_i^T (w_ij - t_i)."""
    px, py = p[:, 0], p[:, 1]  # (f, 3)
    g = (px[:, :, None] * px[:, None] + py[:, :, None] * py[:, None]).reshape(-1, 9)
    a = (c.T @ g).reshape(-1, 3, 3) + 1e-9 * np.eye(3)
    cwx, cwy = c * wx, c * wy
    b = cwx.T @ px + cwy.T @ py - c.T @ (px * t[:, :1] + py * t[:, 1:])
    return np.linalg.solve(a, b[..., None])[..., 0]


def _solve_cameras(wx, wy, c, s):
    """Per frame: the 2x4 affine camera [P_i | t_i] from the points (x and y rows share H_i)."""
    st = np.concatenate([s, np.ones((s.shape[0], 1))], axis=1)  # (n, 4)
    h = (c @ (st[:, :, None] * st[:, None]).reshape(-1, 16)).reshape(-1, 4, 4) + 1e-9 * np.eye(4)
    rhs = np.stack([(c * wx) @ st, (c * wy) @ st], axis=2)  # (f, 4, 2)
    cam = np.linalg.solve(h, rhs)  # (f, 4, 2)
    return np.transpose(cam[:, :3], (0, 2, 1)), cam[:, 3]


def _cost(wx, wy, c, p, t, s):
    rx = wx - (s @ p[:, 0].T).T - t[:, :1]
    ry = wy - (s @ p[:, 1].T).T - t[:, 1:]
    return rx, ry, float((c * (rx * rx + ry * ry)).sum())


def _metric_upgrade(p: np.ndarray) -> np.ndarray:
    """Q (3x3) with P_i Q scaled-orthonormal rows for every frame (least squares)."""
    a, b = p[:, 0], p[:, 1]

    def sym_row(u, v):  # coefficients of u^T L v in the 6 unknowns of symmetric L
        return np.stack([u[:, 0] * v[:, 0], u[:, 1] * v[:, 1], u[:, 2] * v[:, 2],
                         u[:, 0] * v[:, 1] + u[:, 1] * v[:, 0],
                         u[:, 0] * v[:, 2] + u[:, 2] * v[:, 0],
                         u[:, 1] * v[:, 2] + u[:, 2] * v[:, 1]], axis=1)

    eqs = np.concatenate([sym_row(a, a) - sym_row(b, b), sym_row(a, b)])
    # Fix the scale: the mean squared camera scale is 1.
    norm = (sym_row(a, a) + sym_row(b, b)).mean(axis=0) / 2
    # Minimise |eqs l|^2 subject to norm . l = 1 through a small KKT system.
    k = np.zeros((7, 7))
    k[:6, :6] = eqs.T @ eqs
    k[:6, 6] = k[6, :6] = norm
    rhs = np.zeros(7)
    rhs[6] = 1.0
    l6 = np.linalg.lstsq(k, rhs, rcond=None)[0][:6]
    lmat = np.array([[l6[0], l6[3], l6[4]], [l6[3], l6[1], l6[5]], [l6[4], l6[5], l6[2]]])
    vals, vecs = np.linalg.eigh(lmat)
    if vals.min() <= 0:
        logger.warning("metric upgrade: L not positive definite (eigenvalues %s); clipped", np.round(vals, 6))
    vals = np.maximum(vals, 1e-6 * max(vals.max(), 1e-12))
    return vecs * np.sqrt(vals)


def factorize(points: np.ndarray, *, weights: np.ndarray | None = None, robust_iterations: int = 2,
              iterations: int = 60, tolerance: float = 1e-7, huber: float = 2.5) -> Factorization:
    """Rigid structure from motion of image tracks with missing entries.

    Parameters
    ----------
    points : (f, n, 2) float
        Image position of track ``j`` in frame ``i`` (the measurement matrix W, see
        :func:`measurement_matrix`); NaN where the track is missing.
    weights : (f, n) float, optional
        Prior confidence per entry (e.g. a flow consistency score); 1 by default.
    robust_iterations : int
        Huber reweighting passes after the first least-squares fit (0 = plain least squares).
    iterations : int
        Maximum alternations per pass.
    tolerance : float
        Stop a pass when the relative cost decrease is below this.
    huber : float
        Entries whose residual exceeds ``huber`` robust sigmas get weight ``huber * sigma / r``.

    Returns
    -------
    Factorization
    """
    x = np.asarray(points, dtype=np.float64)
    f, n = x.shape[:2]
    if f < 3 or n < 4:
        raise ValueError(f"need at least 3 frames and 4 tracks, got {f} x {n}")
    obs = np.isfinite(x).all(axis=2)
    prior = obs.astype(np.float64) if weights is None else np.where(obs, np.asarray(weights, np.float64), 0.0)
    wx = np.where(obs, x[..., 0], 0.0)
    wy = np.where(obs, x[..., 1], 0.0)
    # Start: rank-3 SVD of the row-centred matrix with the missing entries at the row mean.
    cnt = np.maximum(obs.sum(axis=1), 1)
    mx, my = wx.sum(axis=1) / cnt, wy.sum(axis=1) / cnt
    w0 = np.concatenate([np.where(obs, wx - mx[:, None], 0.0), np.where(obs, wy - my[:, None], 0.0)])
    # Rank 3 through the small (2f x 2f) Gram matrix: a full SVD of a 120 x 20000 matrix costs seconds.
    vals, vecs = np.linalg.eigh(w0 @ w0.T)
    top = np.argsort(vals)[::-1][:3]
    s = w0.T @ vecs[:, top] / np.sqrt(np.maximum(vals[top], 1e-300)) ** 0.5
    c = prior.copy()
    for rpass in range(robust_iterations + 1):
        p, t = _solve_cameras(wx, wy, c, s)
        prev = np.inf
        for it in range(iterations):
            s = _solve_points(wx, wy, c, p, t)
            p, t = _solve_cameras(wx, wy, c, s)
            rx, ry, cost = _cost(wx, wy, c, p, t, s)
            if prev - cost <= tolerance * max(cost, 1e-300):
                break
            prev = cost
        r = np.sqrt(rx * rx + ry * ry)
        sigma = 1.4826 * float(np.median(r[obs])) + 1e-12
        logger.debug("factorisation pass %d: %d alternations, robust sigma %.4g", rpass, it + 1, sigma)
        if rpass < robust_iterations:
            c = prior * np.minimum(1.0, huber * sigma / np.maximum(r, 1e-300))
    q = _metric_upgrade(p)
    p = p @ q
    s = s @ np.linalg.inv(q).T
    # Nearest scaled rotation per frame, then the points once more for those metric cameras.
    uu, ss, vv = np.linalg.svd(p, full_matrices=False)
    r2 = uu @ vv
    rot = np.concatenate([r2, np.cross(r2[:, 0], r2[:, 1])[:, None]], axis=1)
    scale = ss.mean(axis=1)
    pm = scale[:, None, None] * rot[:, :2]
    for _ in range(2):
        s = _solve_points(wx, wy, c, pm, t)
        rx, ry, _ = _cost(wx, wy, c, pm, np.zeros_like(t), s)
        t = np.stack([(c * rx).sum(axis=1), (c * ry).sum(axis=1)], axis=1) / np.maximum(c.sum(axis=1), 1e-12)[:, None]
    rx, ry, _ = _cost(wx, wy, obs.astype(float), pm, t, s)
    rms = float(np.sqrt(((rx * rx + ry * ry)[obs]).mean()))
    return Factorization(shape=s, rotations=rot, scales=scale, translations=t, rms=rms, weights=c)
