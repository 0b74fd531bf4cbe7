"""Dense skin relief from the grey part of the shading residual (intrinsic decomposition + integration).

The residual method (:mod:`lifelike.detail.profile`) explains a few detected lines with valley
profiles. This module explains the whole band of wrinkle-scale shading instead, in four steps, each
a least-squares answer (thesis Eq. (2.10) linearised around the coarse surface, section 2.5):

1. *Shading residual*: ``e_c = log(I_c / s0_c) - smooth(log(I_c / s0_c))`` per channel, high-passed
   at ``sigma`` (the coarse surface and the smooth albedo are the low band).
2. *Intrinsic split* (shading is grey, pigment is not): the grey part ``g = mean_c e_c`` contains
   shading and the luminance of pigment; pigment also moves the chromaticity ``k = e - g``. The
   part of ``g`` predicted by ``k`` (one robust regression per face, so melanin and haemoglobin
   spots of *this* skin are learned from it) is removed, and compact spots (pores, freckles, moles,
   :func:`lifelike.detail.detect.spot_mask`) are zeroed: ``s = g - beta . k``.
3. *Gradient field*: linearised Lambertian SH shading, ``s ~ (d log S / dp) dp + (d log S / dq) dq``;
   the smallest ``(dp, dq)`` that explains ``s`` with a Tikhonov prior ``eps`` (so where the light
   barely changes with the normal, nothing is invented).
4. *Integration*: ``dz`` whose gradients are closest to ``(dp, dq)`` (Poisson, zero outside the
   region, DST on the box), high-passed like the residual; integrability recovers part of what the
   light alone cannot see. The amplitude is then chosen by a line search on the photometric energy
   (``0..1``), so a relief that does not lower the energy is not added.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import fft as sfft
from scipy import ndimage as ndi

from lifelike.detail import detect
from lifelike.detail._shading import masked_gradient, shade_gradients, shade_jacobian

__all__ = ["DenseRelief", "dense_relief", "chroma_split", "poisson_dirichlet"]


@dataclass(frozen=True)
class DenseRelief:
    """What :func:`dense_relief` solved.

    Attributes
    ----------
    dz : (h, w) float64
        Displacement, working-grid pixels (positive = deeper), 0 off the region.
    beta : (2,) float64
        The chromaticity regression of :func:`chroma_split` (zeros without it).
    alpha : float
        Amplitude in [0, 1] the line search kept (``dz`` is already scaled by it).
    shading_residual : (h, w) float64
        The grey shading residual the relief was integrated from.
    """

    dz: np.ndarray
    beta: np.ndarray
    alpha: float
    shading_residual: np.ndarray


def _masked_blur(a: np.ndarray, w: np.ndarray, sigma: float) -> np.ndarray:
    wf = w.astype(np.float32)
    if a.ndim == 3:
        num = cv2.GaussianBlur((a * wf[..., None]).astype(np.float32), (0, 0), sigma)
        den = cv2.GaussianBlur(wf, (0, 0), sigma)[..., None]
    else:
        num = cv2.GaussianBlur((a * wf).astype(np.float32), (0, 0), sigma)
        den = cv2.GaussianBlur(wf, (0, 0), sigma)
    return np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0).astype(np.float64)


def chroma_split(e: np.ndarray, region: np.ndarray, *, iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Grey shading part of a log-residual ``e (h, w, 3)``: ``g - beta . k`` (module docstring, step 2).

    ``beta`` is fitted over ``region`` by iteratively reweighted least squares (Huber weights at
    1.345 robust sigma), so a few strong spots do not set it. Returns the shading residual and beta.
    """
    g = e.mean(axis=2)
    k = e - g[..., None]
    kk = np.stack([k[..., 0], k[..., 2]], axis=-1)  # two independent chroma axes (k sums to 0)
    x, y = kk[region], g[region]
    beta = np.zeros(2)
    if y.size < 10:
        return g, beta
    w = np.ones_like(y)
    for _ in range(iterations):
        a = x * w[:, None]
        beta = np.linalg.lstsq(a.T @ x + 1e-9 * np.eye(2), a.T @ y, rcond=None)[0]
        r = y - x @ beta
        scale = 1.4826 * np.median(np.abs(r)) + 1e-12
        w = np.minimum(1.0, 1.345 * scale / np.maximum(np.abs(r), 1e-12))
    return g - kk @ beta, beta


def poisson_dirichlet(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Least-squares integral of a gradient field on a box with ``dz = 0`` on its border (DST-I)."""
    div = np.zeros_like(p)
    div[:, 1:-1] += 0.5 * (p[:, 2:] - p[:, :-2])
    div[1:-1, :] += 0.5 * (q[2:, :] - q[:-2, :])
    h, w = p.shape
    rhs = sfft.dstn(div, type=1)
    ky = np.pi * np.arange(1, h + 1) / (h + 1)
    kx = np.pi * np.arange(1, w + 1) / (w + 1)
    den = (2 * np.cos(ky)[:, None] - 2) + (2 * np.cos(kx)[None, :] - 2)
    return sfft.idstn(rhs / den, type=1)


def dense_relief(img: np.ndarray, p0: np.ndarray, q0: np.ndarray, coef: np.ndarray, region: np.ndarray,
                 mask: np.ndarray, mm: float, *, sigma_mm: float = 4.0, eps: float = 0.5,
                 spots: bool = True, chroma: bool = True, radius_mm: float | None = 15.0,
                 iterations: int = 1) -> DenseRelief:
    """Displacement ``dz`` (working-grid pixels, positive = deeper) on ``region`` (module docstring).

    Parameters
    ----------
    img : (h, w, 3) float
        The photo on the working grid.
    p0, q0 : (h, w) float
        Coarse depth gradients (the lighting was fitted on these normals).
    coef : (3, 9) float
        SH light.
    region : (h, w) bool
        Where relief may be added (face minus eyes, brows, lips, mouth, glasses, hair).
    mask : (h, w) bool
        Where the coarse surface is valid (for the smooth albedo).
    mm : float
        Working pixels per millimetre.
    sigma_mm, eps : float
        High-pass scale of the residual and the relief; Tikhonov prior of step 3 (log shading per
        unit slope).
    spots : bool
        Zero compact isotropic spots of the residual before integrating.

    Returns
    -------
    DenseRelief
    """
    s0 = np.maximum(shade_gradients(p0, q0, coef), 1e-3)
    log_ratio = np.log(np.maximum(img, 1e-3) / s0)
    sigma = sigma_mm * mm
    low = _masked_blur(log_ratio, mask, sigma)
    e = np.where(region[..., None], log_ratio - low, 0.0)
    s, beta = chroma_split(e, region) if chroma else (e.mean(axis=2), np.zeros(2))
    s = np.where(region, s, 0.0)
    if radius_mm is not None:
        s = s * reliability(p0, q0, mm, radius_mm)
    if spots:
        s = np.where(detect.spot_mask(s, region, mm), 0.0, s)
    S, Sp, Sq = shade_jacobian(p0, q0, coef)
    gp = (Sp / np.maximum(S, 1e-3)).mean(axis=2)
    gq = (Sq / np.maximum(S, 1e-3)).mean(axis=2)
    den = gp * gp + gq * gq + eps * eps
    rows, cols = np.nonzero(region)
    dz = np.zeros(region.shape)
    if rows.size == 0:
        return DenseRelief(dz=dz, beta=beta, alpha=0.0, shading_residual=s)
    box = (slice(max(rows.min() - 2, 0), rows.max() + 3), slice(max(cols.min() - 2, 0), cols.max() + 3))
    left = s
    for _ in range(iterations):
        # the smallest gradient change explaining what is left, projected on integrable fields
        step = np.zeros(region.shape)
        step[box] = poisson_dirichlet(np.where(region, gp * left / den, 0.0)[box],
                                      np.where(region, gq * left / den, 0.0)[box])
        dz += step
        gx, gy = masked_gradient(dz, region)
        left = np.where(region, s - gp * gx - gq * gy, 0.0)
    # the relief's own low band (drift of the integration) goes, as the residual's did
    fade = ndi.distance_transform_edt(region) / max(sigma, 1.0)
    dz = np.where(region, dz - _masked_blur(dz, region, sigma), 0.0) * np.clip(fade, 0.0, 1.0)
    alpha = _amplitude(img, low, s, e, p0, q0, coef, dz, region)
    return DenseRelief(dz=alpha * dz, beta=beta, alpha=alpha, shading_residual=s)


def reliability(p0: np.ndarray, q0: np.ndarray, mm: float, radius_mm: float) -> np.ndarray:
    """``1 / (1 + (kappa R)^2)``: low where the coarse surface bends faster than a radius ``R`` (nose
    wings, lid folds), where a small error of its shape shades like relief."""
    from lifelike.detail._shading import normals_from_gradients

    n = normals_from_gradients(p0, q0)
    dnx = np.gradient(n, axis=1)
    dny = np.gradient(n, axis=0)
    kappa = np.sqrt(np.sum(dnx * dnx + dny * dny, axis=-1)) * mm  # per mm
    return 1.0 / (1.0 + (kappa * radius_mm) ** 2)


def _amplitude(img, low, s, e, p0, q0, coef, dz, region) -> float:
    """The scale in [0, 1] of ``dz`` (steps of 0.25) that minimises the photometric energy on ``region``.

    The albedo is the smooth one times the pigment part of the residual (``e - s``): only what the
    grey shading residual says may be explained by the relief.
    """
    if not region.any():
        return 0.0
    albedo = np.exp(low + e - s[..., None])
    gx, gy = masked_gradient(dz, region)
    best, best_e = 0.0, np.inf
    for a in np.linspace(0.0, 1.0, 5):
        shade = shade_gradients(p0[region] + a * gx[region], q0[region] + a * gy[region], coef)
        r = img[region] - albedo[region] * shade
        energy = float(np.mean(r * r))
        if energy < best_e:
            best, best_e = float(a), energy
    return best
