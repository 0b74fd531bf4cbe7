"""Per-pixel relief by regularised, linearised shape-from-shading (the default method's solver).

Beyond the thesis: instead of one depth scale per wrinkle (Eq. (2.9)), every pixel
of a region gets its own displacement ``dz`` along the camera axis. The energy is Eq. (2.10) with
the displaced normals, plus a bending term and a small pull toward zero::

    E(dz) = sum_i w_i ||I_i - rho_i l.Y(n_i(p0 + Dx dz, q0 + Dy dz))||^2
            + lam_bend ||L dz||^2 + lam_zero ||dz||^2

``Dx, Dy`` are central differences and ``L`` the 5-point Laplacian, with ``dz = 0`` outside the
region (a Dirichlet rim: relief only where it is solved for). It is minimised by Gauss-Newton; each
step is one sparse symmetric positive-definite solve (SuperLU with a fill-reducing ordering), so
the result is deterministic and needs no tuning of an iterative solver.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from lifelike.detail._shading import shade_jacobian

__all__ = ["solve_relief", "grid_operators"]

logger = logging.getLogger(__name__)


def grid_operators(region: np.ndarray):
    """Sparse central-difference and Laplacian operators on the pixels of ``region``.

    Parameters
    ----------
    region : (h, w) bool
        The unknowns; neighbours outside it are held at 0.

    Returns
    -------
    index : (h, w) int64
        Unknown number of each region pixel, -1 elsewhere.
    dx, dy, lap : (n, n) scipy.sparse.csr_matrix
        Central differences in x and y and the 5-point Laplacian, one row per unknown.
    """
    h, w = region.shape
    index = np.full((h, w), -1, np.int64)
    rows, cols = np.nonzero(region)
    n = rows.size
    index[rows, cols] = np.arange(n)

    def neighbour(dr: int, dc: int) -> np.ndarray:
        r, c = rows + dr, cols + dc
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.full(n, -1, np.int64)
        out[ok] = index[r[ok], c[ok]]
        return out

    ids = np.arange(n)
    right, left, down, up = neighbour(0, 1), neighbour(0, -1), neighbour(1, 0), neighbour(-1, 0)

    def difference(plus: np.ndarray, minus: np.ndarray) -> sp.csr_matrix:
        kp, km = plus >= 0, minus >= 0
        r = np.concatenate([ids[kp], ids[km]])
        c = np.concatenate([plus[kp], minus[km]])
        v = np.concatenate([np.full(kp.sum(), 0.5), np.full(km.sum(), -0.5)])
        return sp.csr_matrix((v, (r, c)), shape=(n, n))

    r_l, c_l, v_l = [ids], [ids], [np.full(n, -4.0)]
    for nb in (right, left, down, up):
        k = nb >= 0
        r_l.append(ids[k])
        c_l.append(nb[k])
        v_l.append(np.ones(k.sum()))
    lap = sp.csr_matrix((np.concatenate(v_l), (np.concatenate(r_l), np.concatenate(c_l))), shape=(n, n))
    return index, difference(right, left), difference(down, up), lap


def _albedo_grid(region: np.ndarray, cell: float, lam: float):
    """Bilinear interpolation (n, m) from a coarse grid over ``region``'s box, and its membrane."""
    rows, cols = np.nonzero(region)
    r0, c0 = rows.min(), cols.min()
    gr = (rows - r0) / cell
    gc = (cols - c0) / cell
    nr, nc = int(np.floor(gr.max())) + 2, int(np.floor(gc.max())) + 2
    i0, j0 = np.floor(gr).astype(int), np.floor(gc).astype(int)
    fr, fc = gr - i0, gc - j0
    n = rows.size
    ids = np.arange(n)
    r_l, c_l, v_l = [], [], []
    for di, dj, wv in ((0, 0, (1 - fr) * (1 - fc)), (1, 0, fr * (1 - fc)), (0, 1, (1 - fr) * fc), (1, 1, fr * fc)):
        r_l.append(ids)
        c_l.append((i0 + di) * nc + (j0 + dj))
        v_l.append(wv)
    interp = sp.csr_matrix((np.concatenate(v_l), (np.concatenate(r_l), np.concatenate(c_l))), shape=(n, nr * nc))
    used = np.flatnonzero(np.asarray(interp.sum(axis=0)).ravel() > 0)
    interp = interp[:, used].tocsr()
    full = np.full(nr * nc, -1)
    full[used] = np.arange(used.size)
    gi, gj = np.divmod(used, nc)
    e_r, e_c = [], []
    for di, dj in ((0, 1), (1, 0)):
        ok = (gi + di < nr) & (gj + dj < nc)
        nb = full[((gi + di) * nc + gj + dj)[ok]]
        good = nb >= 0
        e_r.append(np.arange(used.size)[ok][good])
        e_c.append(nb[good])
    e_r, e_c = np.concatenate(e_r), np.concatenate(e_c)
    k = e_r.size
    grad = sp.csr_matrix((np.concatenate([np.ones(k), -np.ones(k)]), (np.tile(np.arange(k), 2), np.concatenate([e_r, e_c]))),
                         shape=(k, used.size))
    return interp, (lam * (grad.T @ grad) + 1e-6 * sp.identity(used.size)).tocsr()


def solve_relief(
    pixels: np.ndarray,
    albedo: np.ndarray,
    p0: np.ndarray,
    q0: np.ndarray,
    coefficients: np.ndarray,
    region: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    lam_bend: float = 0.02,
    lam_zero: float = 1e-3,
    iterations: int = 4,
    initial: np.ndarray | None = None,
    albedo_cell: float | None = None,
    lam_albedo: float = 1.0,
    prior: np.ndarray | None = None,
) -> np.ndarray:
    """Minimise the regularised photometric energy over a per-pixel displacement.

    Parameters
    ----------
    pixels, albedo : (h, w, 3) float
        Photo ``I`` and albedo ``rho`` of Eq. (2.1).
    p0, q0 : (h, w) float
        Gradients of the coarse surface (from its normals).
    coefficients : (3, 9) float
        SH lighting ``l``.
    region : (h, w) bool
        Pixels whose displacement is solved for; 0 elsewhere.
    weights : (h, w) float, optional
        Per-pixel confidence of the data term (1 by default).
    lam_bend, lam_zero : float
        Weights of ``||L dz||^2`` and ``||dz - prior||^2``, relative to a data term in image units
        scaled by the mean squared albedo (so they do not depend on how bright the skin is).
    iterations : int
        Gauss-Newton steps.
    initial : (h, w) float, optional
        Starting displacement (e.g. a coarser level, upsampled).
    prior : (h, w) float, optional
        What ``lam_zero`` pulls toward (default 0), e.g. fitted furrow profiles.
    albedo_cell : float, optional
        If given, a smooth relative albedo correction ``rho (1 + a)`` is solved jointly, ``a``
        bilinear on a grid of this spacing (pixels) with a membrane penalty ``lam_albedo``: the
        low-frequency part of the residual goes to the albedo, the sharp part to the relief.

    Returns
    -------
    (h, w) float64
        The displacement ``dz`` in pixel units (positive = deeper, away from the camera).
    """
    if pixels.shape[:2] != region.shape or albedo.shape != pixels.shape:
        raise ValueError("pixels, albedo and region must share their (h, w)")
    index, dx, dy, lap = grid_operators(region)
    n = int(region.sum())
    dz = np.zeros(region.shape)
    if n == 0:
        return dz
    sel = region
    img, rho = pixels[sel].astype(float), albedo[sel].astype(float)
    w = np.ones(n) if weights is None else weights[sel].astype(float)
    scale = 1.0 / max(float(np.mean(rho * rho)), 1e-6)
    x = np.zeros(n) if initial is None else initial[sel].astype(float)
    target = np.zeros(n) if prior is None else prior[sel].astype(float)
    reg = lam_bend * (lap.T @ lap) + lam_zero * sp.identity(n, format="csr")
    reg = reg.tocsr()
    dxt, dyt = dx.T.tocsr(), dy.T.tocsr()
    interp, reg_a = _albedo_grid(region, albedo_cell, lam_albedo) if albedo_cell else (None, None)
    alb = np.zeros(interp.shape[1]) if interp is not None else None
    for it in range(iterations):
        p = p0[sel] + dx @ x
        q = q0[sel] + dy @ x
        s, s_p, s_q = shade_jacobian(p, q, coefficients)
        gain = 1.0 + (interp @ alb if interp is not None else 0.0)
        rho_k = rho * np.reshape(gain, (-1, 1))
        r = img - rho_k * s
        jp, jq = rho_k * s_p, rho_k * s_q
        ww = w * scale
        a_pp = ww * np.sum(jp * jp, axis=1)
        a_qq = ww * np.sum(jq * jq, axis=1)
        a_pq = ww * np.sum(jp * jq, axis=1)
        b_p = ww * np.sum(jp * r, axis=1)
        b_q = ww * np.sum(jq * r, axis=1)
        cross = dxt @ sp.diags(a_pq) @ dy
        a = dxt @ sp.diags(a_pp) @ dx + dyt @ sp.diags(a_qq) @ dy + cross + cross.T + reg
        b = dxt @ b_p + dyt @ b_q - reg @ x + lam_zero * target
        if interp is not None:
            # joint system [dz, a]: d r / d a = rho s (per channel) through the interpolation
            ja = rho * s
            c_pa = ww * np.sum(jp * ja, axis=1)
            c_qa = ww * np.sum(jq * ja, axis=1)
            off = dxt @ sp.diags(c_pa) @ interp + dyt @ sp.diags(c_qa) @ interp
            a_aa = interp.T @ sp.diags(ww * np.sum(ja * ja, axis=1)) @ interp + reg_a
            a = sp.bmat([[a, off], [off.T, a_aa]])
            b = np.concatenate([b, interp.T @ (ww * np.sum(ja * r, axis=1)) - reg_a @ alb])
        step = spla.spsolve(a.tocsc(), b, permc_spec="MMD_AT_PLUS_A")
        if interp is not None:
            alb = alb + step[n:]
            step = step[:n]
        x = x + step
        logger.debug("sfs iteration %d: |step| %.3g, data %.4g", it, np.abs(step).max(), float(np.mean(r * r)))
    dz[sel] = x
    return dz
