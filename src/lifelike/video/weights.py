"""Blendshape weights from landmark displacements: bounded least squares over all frames (thesis 4.7).

For all frames at once

    min_w  sum_t |W_t (A w_t - d_t)|^2 + lambda sum_t |w_t - w_{t-1}|^2 + sum_k mu_k w_k^2 + beta_k w_k
           + gamma sum_pairs (w_L - w_R)^2,     0 <= w <= 1,

with ``A`` the rig's landmark response per blendshape (detector space), ``d_t`` the performer's
displacement, and ``W_t`` a whitening of the landmark noise: the detector's landmarks do not rotate
rigidly with the head, and what they report for a *neutral* face under head rotation (measured on
renders of the rig, :class:`~lifelike.video.performance.RigLandmarks`) is several pixels at the
brows, as large as a brow raise. ``W_t = Sigma^{-1/2}`` for ``Sigma = sigma^2 I + (1/n) sum_i r_i r_i^T``
over those ``n`` pose residuals ``r_i`` (a generalised least squares: displacements that look like
a head turn count little, the rest fully). Solved by accelerated projected gradient (FISTA) on all
frames at once, or, as the reference, block Gauss-Seidel of exact per-frame BVLS
(:func:`scipy.optimize.lsq_linear`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

__all__ = ["solve_weights", "mirror_pairs", "noise_whitener"]


def noise_whitener(samples: np.ndarray, floor: float = 1.0):
    """The whitening ``Sigma^{-1/2}`` (up to scale) of structured noise given by samples.

    ``Sigma = sigma^2 I + (1/n) sum_i r_i r_i^T`` with ``sigma^2`` = ``floor`` times the samples'
    mean variance per coordinate, so ``Sigma^{-1/2} ~ I - V^T diag(1 - sqrt(sigma^2 / (e + sigma^2))) V``
    for the samples' principal directions ``V`` and variances ``e``.

    Parameters
    ----------
    samples : (n, D) or (g, n, D) float
        Noise samples (one set, or one per frame).
    floor : float
        White-noise floor relative to the mean variance per coordinate (> 0; large: no whitening).

    Returns
    -------
    directions : (g, n, D) float64
        Orthonormal rows ``V``.
    shrink : (g, n) float64
        ``1 - sqrt(sigma^2 / (e + sigma^2))`` per direction, in [0, 1).
    """
    if floor <= 0:
        raise ValueError("floor must be positive (the noise covariance must be invertible)")
    x = np.asarray(samples, np.float64)
    x = x[None] if x.ndim == 2 else x
    _, sv, vt = np.linalg.svd(x, full_matrices=False)
    ev = sv**2 / x.shape[1]
    sigma2 = floor * ev.sum(axis=1, keepdims=True) / x.shape[2] + 1e-300
    return vt, 1.0 - np.sqrt(sigma2 / (ev + sigma2))


def _whiten(y: np.ndarray, directions: np.ndarray, shrink: np.ndarray) -> np.ndarray:
    """Apply :func:`noise_whitener`'s result to ``y (g, D, K)`` (batch axes broadcast)."""
    c = (directions @ y) * shrink[:, :, None]
    return y - np.transpose(directions, (0, 2, 1)) @ c


def solve_weights(basis: np.ndarray, targets: np.ndarray, *, smoothness: float = 0.02, ridge: float = 1e-3,
                  coordinate_weights: np.ndarray | None = None, sweeps: int = 4,
                  sparsity: float = 0.0, init: np.ndarray | None = None, solver: str = "fista",
                  iterations: int = 3000, pairs=(), symmetry: float = 0.0, nuisance: np.ndarray | None = None,
                  nuisance_floor: float = 1.0, reweight: bool = False, frame_weights=None) -> np.ndarray:
    """Bounded least squares for blendshape weights of all frames with a temporal smoothness term.

    Parameters
    ----------
    basis : (K, m, c) or (f, K, m, c) float
        Landmark displacement of each blendshape at weight 1 (the same for every frame, or one per
        frame, e.g. projected by that frame's head pose).
    targets : (f, m, c) float
        Observed displacement per frame.
    smoothness, ridge : float
        ``lambda`` relative to the mean ``trace(A^T A) / K``; ``mu`` per channel relative to that
        channel's ``(A^T A)_kk``.
    sparsity : float
        ``beta`` of an extra ``sum_k beta (A^T A)_kk w_k`` term: few channels explain a frame, and
        each is shrunk by about ``beta / 2`` in weight.
    coordinate_weights : (c,) float, optional
        Weight of each coordinate's residual (MediaPipe's z is the least reliable).
    sweeps : int
        Block Gauss-Seidel sweeps over the frames (alternately forward and backward): each frame's
        bounded least squares (:func:`scipy.optimize.lsq_linear`, BVLS) with its neighbours fixed.
    init : (f, K) float, optional
        Starting weights (default: each frame solved alone).
    solver : {"fista", "bvls"}
        ``"fista"``: accelerated projected gradient on all frames at once (vectorised);
        ``"bvls"``: block Gauss-Seidel of exact per-frame BVLS solves (slow, the reference).
    iterations : int
        FISTA iterations at most.
    pairs : sequence of (int, int)
        Left/right channel pairs (:func:`mirror_pairs`).
    symmetry : float
        ``gamma`` of ``gamma (A^T A)_kk (w_left - w_right)^2`` per pair.
    nuisance : (n, m, c) or (f, n, m, c) float, optional
        Samples of structured landmark noise (e.g. the detector's pose residuals,
        :attr:`RigLandmarks.pose_residuals`; one set, or one per frame like ``basis``): the data
        term is whitened by their covariance plus a white floor (:func:`noise_whitener`).
    nuisance_floor : float
        That floor, relative to the samples' mean variance per coordinate.
    reweight : bool
        Solve, weight each frame's data term by ``min(1, (median rms / rms_t)^2)`` of the whitened
        residuals (the inverse of its noise variance as the fit sees it, relative to the median
        frame's), and solve again from there. Ridge, L1 and symmetry follow the weight (they are
        relative to the frame's ``(A^T A)_kk``), the temporal term does not: a frame where the
        detector strays beyond the noise model (a head turned 50 degrees) leans on its neighbours.
    frame_weights : (f,) float, optional
        A weight in [0, 1] on each frame's data term, like the reweighting's (0: the frame's weights
        come from its neighbours through the temporal term alone).

    Returns
    -------
    (f, K) float64 in [0, 1]
    """
    a, d, per_frame = _whitened_system(basis, targets, coordinate_weights, nuisance, nuisance_floor)
    # lambda's scale: the mean trace(A^T A) / K of the unweighted frames
    scale = max(float(np.mean(np.einsum("fik,fik->f", a, a))) / max(a.shape[2], 1), 1e-300)
    prior = dict(ridge=ridge, sparsity=sparsity, pairs=pairs if symmetry > 0 else (), symmetry=symmetry,
                 lam=smoothness * scale if targets.shape[0] > 1 else 0.0, scale=scale)
    if frame_weights is not None and targets.shape[0] > 1:
        root = np.sqrt(np.clip(np.asarray(frame_weights, np.float64), 0.0, 1.0))
        a, d, per_frame = a * root[:, None, None], d * root[:, None], True
    solve = dict(solver=solver, sweeps=sweeps, iterations=iterations)
    w = _solve_system(a, d, per_frame, init, prior, **solve)
    if reweight and targets.shape[0] > 1:
        rms = np.sqrt(((np.einsum("fik,fk->fi", a, w) - d) ** 2).mean(axis=1))
        root = np.minimum(1.0, np.median(rms) / np.maximum(rms, 1e-300))
        w = _solve_system(a * root[:, None, None], d * root[:, None], True, w, prior, **solve)
    return w


def _solve_system(a, d, per_frame, init, prior, *, solver, sweeps, iterations) -> np.ndarray:
    """``(f, K)`` weights of the whitened system ``a (f or 1, D, K)``, ``d (f, D)`` under the
    priors of :func:`solve_weights` (``prior``: ridge, sparsity, pairs, symmetry, lam, scale)."""
    k = a.shape[2]
    g = np.einsum("fik,fil->fkl", a, a)
    # Ridge and L1 per channel in proportion to the channel's own strength diag(G): a weak shape
    # (a blink moves a few landmarks by a few mm) is shrunk by the same *weight* as a strong one.
    diag = np.einsum("fkk->fk", g) + 1e-12 * prior["scale"]
    h = g + prior["ridge"] * diag[:, :, None] * np.eye(k)  # G + mu = L L^T
    _add_symmetry(h, diag, prior["pairs"], prior["symmetry"])
    atd = np.einsum("fik,fi->fk", a, d) if per_frame else d @ a[0]
    rhs = atd - 0.5 * prior["sparsity"] * diag  # + beta sum(w): an L1 prior, linear since w >= 0
    if solver == "bvls":
        w = _block_gauss_seidel(np.linalg.cholesky(h), rhs, prior["lam"], sweeps, init)
    elif solver == "fista":
        w = _fista(h, rhs, prior["lam"], init, iterations)
    else:
        raise ValueError(f"unknown solver {solver!r}; use 'fista' or 'bvls'")
    return np.clip(w, 0.0, 1.0)


def _whitened_system(basis, targets, coordinate_weights, nuisance, nuisance_floor):
    """The least-squares system of :func:`solve_weights`: ``a (f or 1, c m, K)`` and ``d (f, c m)``
    with each coordinate weighted and, given ``nuisance``, whitened by its covariance; and whether
    ``a`` differs per frame."""
    f, m, dim = targets.shape
    per_frame = basis.ndim == 4
    b = basis if per_frame else basis[None]
    k = b.shape[1]
    cw = np.ones(dim) if coordinate_weights is None else np.sqrt(np.asarray(coordinate_weights, np.float64))
    a = np.transpose((b * cw).reshape(b.shape[0], k, -1), (0, 2, 1))  # (f or 1, c m, K)
    d = (targets * cw).reshape(f, -1)
    if nuisance is not None and len(nuisance):
        noise = np.asarray(nuisance, np.float64)
        noise = (noise * cw).reshape(noise.shape[:-2] + (-1,))
        directions, shrink = noise_whitener(noise, nuisance_floor)
        a = _whiten(a, directions, shrink)
        d = _whiten(d[:, :, None], directions, shrink)[:, :, 0]
        per_frame = per_frame or a.shape[0] > 1
    return a, d, per_frame


def _add_symmetry(h: np.ndarray, diag: np.ndarray, pairs, symmetry: float) -> None:
    """Add ``gamma (w_L - w_R)^2`` per left/right pair to the normal matrices ``h`` in place."""
    for left, right in pairs:
        # the detector moves both eyes (brows) together, so a lone left or right basis vector
        # cannot tell a blink from a wink; a mild symmetry prior splits it.
        gam = symmetry * 0.5 * (diag[:, left] + diag[:, right])
        h[:, left, left] += gam
        h[:, right, right] += gam
        h[:, left, right] -= gam
        h[:, right, left] -= gam


def _block_gauss_seidel(chol, rhs, lam, sweeps, init):
    """Exact per-frame BVLS (:func:`scipy.optimize.lsq_linear`) with the neighbours fixed, swept."""
    f, k = rhs.shape
    per_frame = chol.shape[0] > 1
    c = np.stack([np.linalg.solve(chol[t if per_frame else 0], rhs[t]) for t in range(f)])
    lts = np.transpose(chol, (0, 2, 1))  # |A w - d|^2 + mu|w|^2 + beta sum w = |L^T w - c|^2 + const
    root, eye = np.sqrt(lam), np.eye(k)
    w = np.zeros((f, k)) if init is None else np.clip(np.asarray(init, np.float64), 0, 1).copy()
    if init is None:
        for t in range(f):
            w[t] = lsq_linear(lts[t if per_frame else 0], c[t], bounds=(0.0, 1.0), method="bvls").x
    for sweep in range(sweeps if lam > 0 else 0):
        order = range(f) if sweep % 2 == 0 else range(f - 1, -1, -1)
        change = 0.0
        for t in order:
            nb = [w[u] for u in (t - 1, t + 1) if 0 <= u < f]
            a_t = np.concatenate([lts[t if per_frame else 0]] + [root * eye] * len(nb))
            b_t = np.concatenate([c[t]] + [root * v for v in nb])
            new = lsq_linear(a_t, b_t, bounds=(0.0, 1.0), method="bvls").x
            change = max(change, float(np.abs(new - w[t]).max()))
            w[t] = new
        if change < 1e-4:
            break
    return w


def _fista(h, rhs, lam, init, iterations):
    """Accelerated projected gradient on all frames at once (vectorised; monotone restarts).

    Minimises ``sum_t 1/2 w_t^T H_t w_t - rhs_t . w_t + lam/2 sum_t |w_t - w_{t-1}|^2`` over
    ``[0, 1]``; ``h`` is ``(1 or f, K, K)``.
    """
    f, k = rhs.shape
    step = 1.0 / (float(np.linalg.eigvalsh(h).max()) + 4.0 * lam)

    def grad(w):
        g = np.einsum("fkl,fl->fk", np.broadcast_to(h, (f, k, k)), w) - rhs
        if lam > 0 and f > 1:
            lap = 2 * w
            lap[0] -= w[0]
            lap[-1] -= w[-1]
            lap[1:] -= w[:-1]
            lap[:-1] -= w[1:]
            g = g + lam * lap
        return g

    def energy(w):
        e = 0.5 * np.einsum("fk,fkl,fl->", w, np.broadcast_to(h, (f, k, k)), w) - (rhs * w).sum()
        return e + 0.5 * lam * float((np.diff(w, axis=0) ** 2).sum())

    w = np.zeros((f, k)) if init is None else np.clip(np.asarray(init, np.float64), 0, 1)
    y, t, e_prev = w.copy(), 1.0, energy(w)
    for _ in range(iterations):
        w_new = np.clip(y - step * grad(y), 0.0, 1.0)
        e_new = energy(w_new)
        if e_new > e_prev:  # restart the momentum (keeps the descent monotone)
            y, t = w.copy(), 1.0
            continue
        t_new = 0.5 * (1 + np.sqrt(1 + 4 * t * t))
        y = w_new + ((t - 1) / t_new) * (w_new - w)
        if np.abs(w_new - w).max() < 1e-6:
            w = w_new
            break
        w, t, e_prev = w_new, t_new, e_new
    return w


def mirror_pairs(names) -> list[tuple[int, int]]:
    """Index pairs of left/right channels: ``...Left``/``...Right`` (ARKit) or ``..._L``/``..._R``."""
    index = {n: i for i, n in enumerate(names)}
    out = []
    for n, i in index.items():
        for a, b in (("Left", "Right"), ("_L", "_R")):
            if n.endswith(a) and n[: -len(a)] + b in index:
                out.append((i, index[n[: -len(a)] + b]))
    return out
