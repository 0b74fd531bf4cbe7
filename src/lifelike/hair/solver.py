"""Batched Levenberg-Marquardt and the projected-strand energies of section 3.6, Eqs. (3.10)-(3.14).

Many small independent least-squares problems (one per strand or per group) are solved at once:
one residual evaluation covers the whole batch, the Jacobian is taken by forward differences, and
every problem keeps its own damping, so the result of a problem does not depend on the others in
its batch (the batch can be split across workers and stay bit-identical).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

__all__ = ["batched_lm", "resample_arclength", "strand_energy_residuals"]


def batched_lm(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, lower: np.ndarray,
               upper: np.ndarray, *, iterations: int = 40, rel_step: float = 1e-6,
               damping: float = 1e-3, colors: np.ndarray | None = None,
               sparsity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Minimise ``sum(fun(x)[b]**2)`` for every problem ``b`` of a batch, within box bounds.

    Parameters
    ----------
    fun : callable
        ``(B, P) -> (B, R)`` residuals, vectorised over the batch.
    x0 : (B, P) float
        Starting points.
    lower, upper : (P,) or (B, P) float
        Box bounds (the step is clipped into them).
    iterations : int
        Gauss-Newton steps.
    rel_step : float
        Forward-difference step relative to ``1 + |x|``.
    damping : float
        Initial Marquardt damping (scaled by the diagonal of ``J^T J``).
    colors : (P,) int, optional
        Columns of one colour touch disjoint residuals and are differenced together (one
        residual evaluation per colour instead of per parameter).
    sparsity : (R, P) bool, optional
        Which residuals each parameter touches (required with ``colors``).

    Returns
    -------
    x : (B, P) float
    cost : (B,) float
        Final ``sum(residual**2)`` per problem.
    """
    # Thousands of tiny solves: BLAS threads only add contention (10x slower on a busy machine).
    with threadpool_limits(limits=1, user_api="blas"):
        return _lm(fun, x0, lower, upper, iterations, rel_step, damping, colors, sparsity)


def _lm(fun, x0, lower, upper, iterations, rel_step, damping, colors, sparsity):
    x = np.clip(np.array(x0, float), lower, upper)
    lower = np.broadcast_to(lower, x.shape)
    upper = np.broadcast_to(upper, x.shape)
    b, p = x.shape
    res = fun(x)
    cost = np.sum(res * res, axis=1)
    lam = np.full(b, damping)
    eye = np.eye(p)[None]
    for _ in range(iterations):
        h = rel_step * (1.0 + np.abs(x))
        # Step backward at the upper bound so the difference stays inside the box.
        h = np.where(x + h > upper, -h, h)
        jac = np.empty((b, res.shape[1], p))
        if colors is None:
            for k in range(p):
                xk = x.copy()
                xk[:, k] += h[:, k]
                jac[:, :, k] = (fun(xk) - res) / h[:, k, None]
        else:
            for c in np.unique(colors):
                cols = np.nonzero(colors == c)[0]
                xk = x.copy()
                xk[:, cols] += h[:, cols]
                diff = fun(xk) - res
                jac[:, :, cols] = diff[:, :, None] * sparsity[None, :, cols] / h[:, None, cols]
        jt = jac.transpose(0, 2, 1)
        jtj = jt @ jac
        jtr = (jt @ res[:, :, None])[:, :, 0]
        diag = np.diagonal(jtj, axis1=1, axis2=2)
        scale = np.maximum(diag, 1e-9 * (diag.max(axis=1, keepdims=True) + 1e-12))
        a = jtj + lam[:, None, None] * scale[:, :, None] * eye
        step = np.linalg.solve(a, -jtr[:, :, None])[:, :, 0]
        x_new = np.clip(x + step, lower, upper)
        res_new = fun(x_new)
        cost_new = np.sum(res_new * res_new, axis=1)
        better = cost_new < cost
        x[better], res[better], cost[better] = x_new[better], res_new[better], cost_new[better]
        lam = np.where(better, np.maximum(lam * 0.3, 1e-9), np.minimum(lam * 10.0, 1e9))
    return x, cost


def resample_arclength(points: np.ndarray, count: int) -> np.ndarray:
    """Resample polylines at ``count`` points equally spaced in arc length.

    Parameters
    ----------
    points : (B, K, D) float
    count : int

    Returns
    -------
    (B, count, D) float
    """
    seg = np.linalg.norm(np.diff(points, axis=1), axis=2)
    cum = np.concatenate([np.zeros((points.shape[0], 1)), np.cumsum(seg, axis=1)], axis=1)
    total = np.maximum(cum[:, -1:], 1e-12)
    u = cum / total
    target = np.linspace(0.0, 1.0, count)
    k = points.shape[1]
    # u is sorted along each row: counting how many knots lie at or below each target is a
    # batched searchsorted.
    idx = np.sum(u[:, None, :] <= target[None, :, None], axis=2) - 1
    idx = np.clip(idx, 0, k - 2)
    u0 = np.take_along_axis(u, idx, axis=1)
    u1 = np.take_along_axis(u, idx + 1, axis=1)
    f = np.clip((target[None] - u0) / np.maximum(u1 - u0, 1e-12), 0.0, 1.0)[:, :, None]
    p0 = np.take_along_axis(points, idx[:, :, None], axis=1)
    p1 = np.take_along_axis(points, idx[:, :, None] + 1, axis=1)
    return p0 + f * (p1 - p0)


def strand_energy_residuals(model: np.ndarray, observed: np.ndarray, *,
                            weights=(1.0, 1.0, 1.0, 1.0), along: float = 0.0) -> np.ndarray:
    """Residuals whose squares sum to Eq. (3.10): ``E_len + E_ori + E_tip + E_cur``.

    Both inputs are projected strands sampled the same way (same point index, or equal arc
    length), root first.

    * Eq. (3.11) ``E_len``: the root-to-tip vectors differ,
    * Eq. (3.12) ``E_ori``: the root-to-tip angles differ (wrapped, times the observed chord
      length so the term is in pixels like the others),
    * Eq. (3.13) ``E_tip``: the tips differ,
    * Eq. (3.14) ``E_cur``: the signed perpendicular distances of the points from their own
      root-tip chord differ (the curl profile; signed so that a coil's phase counts).

    Parameters
    ----------
    model, observed : (..., K, 2) float
    weights : 4 floats
        Weights of the four terms.
    along : float
        Weight of the companion of ``E_cur`` along the chord (the distance of each point's foot
        from the root); 0 leaves the thesis's four terms. With point-index correspondence it
        makes the comparison cover every coordinate of every point.

    Returns
    -------
    (..., 5 + K) float, or (..., 5 + 2K) with ``along > 0``
    """
    w_len, w_ori, w_tip, w_cur = weights
    cm = model[..., -1, :] - model[..., 0, :]
    co = observed[..., -1, :] - observed[..., 0, :]
    e_len = cm - co
    lo = np.linalg.norm(co, axis=-1)
    ang = np.arctan2(cm[..., 1], cm[..., 0]) - np.arctan2(co[..., 1], co[..., 0])
    ang = (ang + np.pi) % (2 * np.pi) - np.pi
    e_ori = ang * lo
    e_tip = model[..., -1, :] - observed[..., -1, :]

    def chord_frame(x, c):
        u = c / np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), 1e-12)
        d = x - x[..., :1, :]
        return (d[..., 0] * u[..., None, 1] - d[..., 1] * u[..., None, 0],
                d[..., 0] * u[..., None, 0] + d[..., 1] * u[..., None, 1])

    pm, am = chord_frame(model, cm)
    po, ao = chord_frame(observed, co)
    parts = [w_len * e_len, (w_ori * e_ori)[..., None], w_tip * e_tip, w_cur * (pm - po)]
    if along > 0:
        parts.append(along * (am - ao))
    return np.concatenate(parts, axis=-1)
