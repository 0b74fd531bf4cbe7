"""Scene lighting and albedo from one photo and its coarse normals: Eq. (2.1), section 2.3.

``I_i = rho_i (l . Y(n_i))`` per colour channel, with 9 SH coefficients ``l`` per channel (the
basis of :mod:`lifelike.render.sh`) and an albedo ``rho``. A free per-pixel albedo explains any
light (``rho = I / (l . Y)``), so while ``l`` is fitted the albedo is constrained:

* it starts as the mean skin colour over the mask (the thesis's initial albedo);
* it is then re-estimated as a *low-frequency* field (normalised Gaussian smoothing of
  ``I / (l . Y)``, sigma = ``albedo_sigma``, about a twentieth of the face): blotches and
  regions (lips, brows, beard shadow) are albedo, wrinkle-scale shading is not;
* its mean over the mask stays the skin mean, which fixes the global scale ambiguity
  (``rho s``, ``l / s``): the coefficients are reported in that normalisation;
* robust Tukey weights (per pixel, from all three channels' residuals, scale from the MAD)
  reject specular highlights, hair, glasses and cast shadows.

A single view leaves some light directions almost unobserved (a frontal face's 9 x 9 normal
matrix has a condition number over 1000; its weakest direction is a light from behind the
head), so ``l`` is a ridge estimate pulled toward the best "ambient + one distant light" fit:
the data decides every well-observed direction, the single light the unobserved ones.

``l`` and ``rho`` alternate until the robust residual variance stops falling (relative decrease
below ``tolerance``) or ``max_iterations``. Only then is the per-pixel de-lit albedo
``I / (l . Y)`` formed (the exported albedo texture).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from lifelike.errors import NoFaceError
from lifelike.render.sh import LAMBERT_BANDS, SH_CONSTANTS, sh_basis, shading
from lifelike.types import Lighting

__all__ = ["fit_lighting", "relight", "residual", "low_frequency_albedo"]

logger = logging.getLogger(__name__)

_TUKEY_C = 4.685  # 95% efficiency of the biweight at the normal distribution
_MIN_PIXELS = 64


def _smooth_at(points, values, weights, sigma, queries):
    """Normalised Gaussian smoothing of scattered samples, read back at query points.

    ``sum_q G(p - q) w_q v_q / sum_q G(p - q) w_q``: samples are splatted onto a grid of cell
    ``sigma / 3`` (so the cost is the sample count, not the image size), blurred, and read with
    bilinear interpolation. ``points``/``queries`` are ``(k, 2)`` ``(x, y)`` pixels, ``values``
    ``(k, c)``, ``weights`` ``(k,)``; returns ``(q, c)`` float64 (0 where no sample reaches).
    """
    cell = max(1.0, sigma / 3.0)
    origin = np.minimum(points.min(axis=0), queries.min(axis=0)) - 3 * sigma
    extent = np.maximum(points.max(axis=0), queries.max(axis=0)) + 3 * sigma - origin
    gw, gh = (int(np.ceil(e / cell)) + 2 for e in extent)
    g = np.rint((points - origin) / cell).astype(np.int64)
    cells = g[:, 1] * gw + g[:, 0]
    stack = np.empty((gh, gw, values.shape[1] + 1), np.float32)
    for c in range(values.shape[1]):
        stack[..., c] = np.bincount(cells, weights * values[:, c], minlength=gh * gw).reshape(gh, gw)
    stack[..., -1] = np.bincount(cells, weights, minlength=gh * gw).reshape(gh, gw)
    stack = cv2.GaussianBlur(stack, (0, 0), sigma / cell, borderType=cv2.BORDER_CONSTANT)
    q = (queries - origin) / cell
    q0 = np.floor(q).astype(np.int64)
    f = q - q0
    read = 0.0
    for dy in (0, 1):
        for dx in (0, 1):
            wgt = np.abs(1 - dx - f[:, 0]) * np.abs(1 - dy - f[:, 1])
            read = read + wgt[:, None] * stack[q0[:, 1] + dy, q0[:, 0] + dx].astype(np.float64)
    den = read[:, -1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 1e-6 * max(float(weights.max()), 1e-12), read[:, :-1] / den, 0.0)


def low_frequency_albedo(albedo: np.ndarray, mask: np.ndarray, sigma: float, weights: np.ndarray | None = None) -> np.ndarray:
    """Normalised Gaussian smoothing of an albedo image over a mask.

    ``sum G(p - q) w_q rho_q / sum G(p - q) w_q`` over masked ``q``: pixels outside the mask (or
    with weight 0) do not bleed in.

    Parameters
    ----------
    albedo : (h, w, 3) float
    mask : (h, w) bool
    sigma : float
        Gaussian standard deviation in pixels.
    weights : (h, w) float, optional
        Per-pixel confidence (e.g. robust weights); default 1 on the mask.

    Returns
    -------
    (h, w, 3) float64
        Smoothed albedo on the mask, 0 elsewhere.
    """
    mask = np.asarray(mask, dtype=bool)
    out = np.zeros(mask.shape + (3,))
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return out
    w = np.ones(ys.size) if weights is None else np.asarray(weights, np.float64)[ys, xs]
    xy = np.stack([xs, ys], axis=1).astype(np.float64)
    out[ys, xs] = _smooth_at(xy, np.asarray(albedo, np.float64)[ys, xs], w, float(sigma), xy)
    return out


def _fibonacci_directions(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


_DIRECTIONS = _fibonacci_directions(4000)
_LOBES = (LAMBERT_BANDS * sh_basis(_DIRECTIONS)).T  # (9, J): unit distant light from each direction
_AMBIENT = np.zeros(9)
_AMBIENT[0] = 1.0 / SH_CONSTANTS[0]  # a uniform light whose shading is 1 everywhere


def _one_light(G, b):
    """Best "ambient + one distant light" fit, Eq. (2.1) with that light, ``(3, 9)``.

    ``G (3, 9, 9)`` and ``b (3, 9)`` are each channel's normal equations. The direction is
    shared by the three channels (searched over 4000 directions), the ambient and the light's
    intensity are per channel and non-negative (solved in closed form per direction).
    """
    u, e = _LOBES, _AMBIENT
    gain = np.zeros(u.shape[1])
    coef = np.zeros((3, 2, u.shape[1]))
    for c in range(3):
        Gu = G[c] @ u
        a11 = np.einsum("kj,kj->j", u, Gu)
        a12 = e @ Gu
        a22 = e @ G[c] @ e
        r1, r2 = u.T @ b[c], e @ b[c]
        det = a11 * a22 - a12**2
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = (a22 * r1 - a12 * r2) / det
            beta = (a11 * r2 - a12 * r1) / det
        # Where the joint optimum has a negative part, the better single term (light or ambient).
        only_a = np.maximum(r1 / a11, 0.0)
        only_b = max(r2 / a22, 0.0)
        both = (alpha >= 0) & (beta >= 0) & (det > 0)
        use_a = ~both & (only_a * r1 >= only_b * r2)
        alpha = np.where(both, alpha, np.where(use_a, only_a, 0.0))
        beta = np.where(both, beta, np.where(use_a, 0.0, only_b))
        # How much each candidate lowers the quadratic cost x.A.x - 2 x.r.
        gain += 2 * (alpha * r1 + beta * r2) - (alpha**2 * a11 + 2 * alpha * beta * a12 + beta**2 * a22)
        coef[c, 0], coef[c, 1] = alpha, beta
    j = int(np.argmax(gain))
    return coef[:, 0, j][:, None] * u[:, j][None, :] + coef[:, 1, j][:, None] * e[None, :]


def _solve_light(Y, rho, I, w, prior_weight):
    """Light per channel, ``(3, 9)``: weighted least squares ``sum w (I_c - rho_c Y l_c)^2``,
    regularised toward the best "ambient + one distant light" (:func:`_one_light`).

    One view sees almost nothing of the light from behind the head: the 9 x 9 normal matrix of
    a frontal face has a condition number over 1000, its weakest direction being a distant
    light from behind. The penalty ``prior_weight * mean(rho^2) * |l - l_one|^2`` lets the data
    decide every well-observed direction (eigenvalues above ``prior_weight``) and the single-
    light model the unobserved ones; ``prior_weight=0`` is plain least squares.
    """
    wn = w / max(float(w.sum()), 1e-12)
    G = np.stack([(Y * (wn * rho[:, c] ** 2)[:, None]).T @ Y for c in range(3)]) + 1e-12 * np.eye(9)
    b = ((wn[:, None] * rho * I).T @ Y)
    if prior_weight <= 0:
        return np.stack([np.linalg.solve(G[c], b[c]) for c in range(3)])
    l_one = _one_light(G, b)
    l = np.zeros((3, 9))
    for c in range(3):
        lam = prior_weight * float(np.average(rho[:, c] ** 2, weights=w + 1e-12))
        l[c] = np.linalg.solve(G[c] + lam * np.eye(9), b[c] + lam * l_one[c])
    return l


def _tukey(res, scale):
    u = np.sqrt(np.mean((res / (_TUKEY_C * scale)) ** 2, axis=1))
    return np.where(u < 1, (1 - u**2) ** 2, 0.0)


def _robust_scale(res, w):
    """Per-channel 1.4826 MAD of the residuals of pixels currently in use."""
    use = w > 0
    r = res[use] if use.sum() >= _MIN_PIXELS else res
    return np.maximum(1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0), 1e-6)


def fit_lighting(
    image: np.ndarray,
    normals: np.ndarray,
    mask: np.ndarray,
    *,
    max_iterations: int = 20,
    tolerance: float = 1e-4,
    albedo_sigma: float | None = None,
    robust: bool = True,
    max_samples: int = 40_000,
    prior_weight: float | None = None,
) -> Lighting:
    """Fit 9 SH coefficients per channel and an albedo to a photo, Eq. (2.1).

    Parameters
    ----------
    image : (h, w, 3) float
        The photo, values in [0, 1].
    normals : (h, w, 3) float
        Unit image-space normals of the coarse surface (toward the camera: negative z).
    mask : (h, w) bool
        Pixels to use (e.g. the face region). Pixels with a zero normal are left out.
    max_iterations : int
        Most alternations of ``l`` and ``rho``.
    tolerance : float
        Stop when the robust residual variance falls by less than this fraction.
    albedo_sigma : float, optional
        Smoothing of the low-frequency albedo, pixels; default ``0.05 sqrt(mask pixels)``
        (about 22 px for a face of 200k pixels), which keeps wrinkle-scale shading out of it.
    prior_weight : float, optional
        Ridge weight (relative to the mean squared albedo) pulling ``l`` toward the best
        "ambient + one distant light"; default 0.01 (eigen-directions of the normalised normal
        matrix below it follow the single light); 0 gives plain least squares.
    robust : bool
        Use Tukey weights against highlights, hair, glasses and shadows.
    max_samples : int
        Fit ``l`` on at most this many pixels (an even stride through the mask).

    Returns
    -------
    Lighting
        ``coefficients`` in the normalisation where the low-frequency albedo's mean over the
        fitted pixels equals ``skin_albedo``; ``albedo`` the per-pixel ``I / (l . Y)`` on the
        mask (clipped to [0, 1], skin mean elsewhere); ``residual_rms`` of
        ``I - rho_low (l . Y)`` over the fitted pixels.
    """
    image = np.asarray(image)
    ys, xs, I_all, n_all = _face_pixels(image, normals, mask)
    n_pix = int(ys.size)
    sigma = float(albedo_sigma) if albedo_sigma is not None else max(2.0, 0.05 * np.sqrt(n_pix))
    ridge = 0.01 if prior_weight is None else float(prior_weight)
    sample = np.arange(0, ys.size, max(1, ys.size // max_samples))
    fit = _Samples(colours=I_all[sample], basis=sh_basis(n_all[sample]),
                   xy=np.stack([xs[sample], ys[sample]], axis=1).astype(np.float64))
    skin = _trimmed_mean(I_all)
    l, w, iterations = _alternate(fit, skin, sigma, ridge, robust=robust, max_iterations=max_iterations,
                                  tolerance=tolerance)
    albedo, rms = _de_lit_albedo(image.shape, ys, xs, I_all, n_all, fit, w, l, sigma, skin)
    logger.debug("fit_lighting: %d pixels, %d iterations, residual rms %.4f", n_pix, iterations, rms)
    return Lighting(coefficients=l, albedo=albedo, skin_albedo=skin, residual_rms=rms, iterations=iterations)


@dataclass(frozen=True)
class _Samples:
    """The pixels ``l`` is fitted on: colours ``I`` (k, 3), SH basis ``Y`` (k, 9), positions (k, 2) ``(x, y)``."""

    colours: np.ndarray
    basis: np.ndarray
    xy: np.ndarray


def _face_pixels(image: np.ndarray, normals, mask):
    """Rows, columns, colours and normals of the mask's pixels with a usable normal and a finite colour."""
    normals, mask = np.asarray(normals), np.asarray(mask, dtype=bool)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be (h, w, 3), got shape {image.shape}")
    if normals.shape != image.shape or mask.shape != image.shape[:2]:
        raise ValueError(f"normals {normals.shape} and mask {mask.shape} must match image {image.shape}")
    ys, xs = np.nonzero(mask)
    I_all = image[ys, xs].astype(np.float64)
    n_all = normals[ys, xs].astype(np.float64)
    good = (np.einsum("ij,ij->i", n_all, n_all) > 0.25) & np.isfinite(I_all).all(axis=1) & np.isfinite(n_all).all(axis=1)
    if not good.all():
        ys, xs, I_all, n_all = ys[good], xs[good], I_all[good], n_all[good]
    if ys.size < _MIN_PIXELS:
        raise NoFaceError(f"only {ys.size} face pixels to estimate the lighting from; use a photo with a larger face")
    return ys, xs, I_all, n_all


def _alternate(fit: _Samples, skin: np.ndarray, sigma: float, ridge: float, *, robust: bool, max_iterations: int,
               tolerance: float):
    """``l`` and the low-frequency ``rho`` in turn until the robust residual variance stops falling.

    Returns the coefficients (3, 9), the last robust weights (k,) and the number of iterations.
    """
    I, Y, xy = fit.colours, fit.basis, fit.xy
    rho = np.broadcast_to(skin, I.shape).copy()
    w = np.ones(len(I))
    l = _solve_light(Y, rho, I, w, ridge)
    variance = np.inf
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        res = I - rho * (Y @ l.T)
        if robust:
            w = _tukey(res, _robust_scale(res, w))
        new_variance = float(np.sum(w[:, None] * res**2) / max(w.sum(), 1.0) / 3.0)
        converged = variance - new_variance < tolerance * variance
        variance = new_variance
        if converged and iterations > 1:
            break
        rho = _skin_normalised(_albedo_field(I, Y, xy, w, l, sigma, xy), skin)
        l = _solve_light(Y, rho, I, w, ridge)
    return l, w, iterations


def _de_lit_albedo(shape, ys, xs, I_all, n_all, fit: _Samples, w, l, sigma, skin):
    """The per-pixel albedo ``I / (l . Y)`` (``shape``, skin mean off the pixels) and the residual
    rms of ``I - rho_low (l . Y)`` over every pixel, in chunks (16 MP photos)."""
    I, Y, xy = fit.colours, fit.basis, fit.xy
    rho_sample = _albedo_field(I, Y, xy, w, l, sigma, xy)
    scale = skin / np.maximum(rho_sample, 0.02).mean(axis=0)
    albedo = np.broadcast_to(skin.astype(np.float32), shape).copy()
    sq = 0.0
    for a in range(0, ys.size, 1 << 18):
        part = slice(a, a + (1 << 18))
        q = np.stack([xs[part], ys[part]], axis=1).astype(np.float64)
        rho_low = np.maximum(_albedo_field(I, Y, xy, w, l, sigma, q), 0.02) * scale
        s_part = shading(n_all[part], l)
        sq += float(np.sum((I_all[part] - rho_low * s_part) ** 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            per_pixel = np.where(s_part > 1e-3, I_all[part] / s_part, rho_low)
        albedo[ys[part], xs[part]] = np.clip(per_pixel, 0.0, 1.0)
    return albedo, float(np.sqrt(sq / (3 * ys.size)))


def _trimmed_mean(colours: np.ndarray, trim: float = 0.1) -> np.ndarray:
    """Mean colour of the pixels whose brightness is within the central ``1 - 2 trim``."""
    lum = colours.mean(axis=1)
    lo, hi = np.quantile(lum, [trim, 1 - trim])
    keep = (lum >= lo) & (lum <= hi)
    return colours[keep].mean(axis=0) if keep.any() else colours.mean(axis=0)


def _albedo_field(I, Y, xy, w, l, sigma, queries):
    """The low-frequency albedo ``I / (l . Y)`` smoothed over the samples, at ``queries``."""
    s = Y @ l.T
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = I / s
    good = (s > 1e-3).all(axis=1) & np.isfinite(ratio).all(axis=1)
    return _smooth_at(xy, np.where(good[:, None], ratio, 0.0), np.where(good, w, 0.0), sigma, queries)


def _skin_normalised(rho, skin):
    """Albedo samples ``(k, 3)`` rescaled so their mean is the skin colour (fixes the scale)."""
    rho = np.maximum(rho, 0.02)
    return rho * (skin / rho.mean(axis=0))


def relight(lighting: Lighting, normals: np.ndarray, albedo: np.ndarray | None = None) -> np.ndarray:
    """Render ``rho (l . Y(n))`` for any normals ``(h, w, 3)`` (default albedo: the fitted one)."""
    rho = lighting.albedo if albedo is None else albedo
    return np.asarray(rho, np.float64) * shading(normals, lighting.coefficients)


def residual(image: np.ndarray, normals: np.ndarray, lighting: Lighting, mask: np.ndarray,
             *, albedo_sigma: float | None = None) -> np.ndarray:
    """The shading the coarse model does not explain: ``I - rho_low (l . Y(n))`` on the mask.

    ``rho_low`` is the fitted albedo smoothed like the fit's own low-frequency albedo (so
    wrinkle-scale shading stays in the residual); 0 off the mask. ``(h, w, 3)`` float64.
    """
    mask = np.asarray(mask, dtype=bool)
    ys, xs = np.nonzero(mask)
    sigma = float(albedo_sigma) if albedo_sigma is not None else max(2.0, 0.05 * np.sqrt(ys.size))
    out = np.zeros(mask.shape + (3,))
    if ys.size == 0:
        return out
    # The smooth albedo from an even stride of samples (it is smooth), read at every pixel.
    sample = np.arange(0, ys.size, max(1, ys.size // 200_000))
    xy = np.stack([xs[sample], ys[sample]], axis=1).astype(np.float64)
    rho = np.asarray(lighting.albedo, np.float64)[ys[sample], xs[sample]]
    for a in range(0, ys.size, 1 << 18):
        yy, xx = ys[a : a + (1 << 18)], xs[a : a + (1 << 18)]
        rho_low = _smooth_at(xy, rho, np.ones(len(sample)), sigma, np.stack([xx, yy], axis=1).astype(np.float64))
        out[yy, xx] = np.asarray(image)[yy, xx] - rho_low * shading(np.asarray(normals)[yy, xx], lighting.coefficients)
    return out
