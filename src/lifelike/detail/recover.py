"""The detail stage: wrinkles into the pixel-aligned surface (thesis chapter 2, Algorithm 1).

Three methods, selected by ``method``:

``"thesis"``
    Section 2.4-2.5 as written: derivative detection (2.4.1), a parabola per cluster (2.4.2), the
    detail map DT (Eq. (2.8)) and one depth scale per wrinkle (Eqs. (2.9)-(2.10)).
``"residual"`` (default)
    Measured better (docs/DESIGN.md, "Wrinkles and detail"): furrows are found as
    elongated line patterns of the *shading residual* (compact spots in it are albedo), their
    centre lines by non-maximum suppression, and each gets a valley profile (a depth per 4 mm of
    line, one width, a small lateral shift, :mod:`lifelike.detail.profile`) fitted to Eq. (2.10)
    with an albedo estimated outside the furrows; a wrinkle whose depth lowers its pixels' energy
    by less than 5 % is dropped, and the others are fitted again without the dropped lines.
``"intrinsic"``
    Dense relief of the whole wrinkle band (:mod:`lifelike.detail.intrinsic`): the grey part of the
    shading residual that its chromaticity does not predict, turned into a gradient field by the
    linearised Eq. (2.1) and integrated (Poisson). Measured better on a real head scan, worse on the
    synthetic furrows' depth (docs/DESIGN.md, "Real skin").

Both run on a working grid of at most ``DetailOptions.working_px_per_mm`` (larger photos are area-
downsampled by an integer factor, and the displacement is upsampled back), so the cost of the
stage stays flat with resolution.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy import ndimage as ndi

from lifelike.detail import detect, intrinsic, profile
from lifelike.detail._shading import (gradients_from_normals, masked_gradient, normals_from_gradients,
                                      photometric_energy, shade_gradients, shade_jacobian)
from lifelike.detail.model import Wrinkle, detail_map_values, wrinkle_geometry
from lifelike.detail.thesis import wrinkle_depths
from lifelike.errors import UsageError
from lifelike.types import FaceMasks, Lighting, PixelSurface

__all__ = ["DetailOptions", "DetailResult", "recover_detail", "METHODS"]

logger = logging.getLogger(__name__)

METHODS = ("residual", "thesis", "intrinsic")


@dataclass(frozen=True)
class DetailOptions:
    """Hyper-parameters of the detail stage (lengths in millimetres of face, see :func:`detect.px_per_mm`).

    Attributes
    ----------
    threshold : float
        Thesis detector: derivative threshold on its normalisation (:func:`detect.derivative_candidates`).
    min_area_mm2 : float
        Clusters smaller than this are dropped (section 2.4.1's area threshold).
    albedo_sigma_mm : float
        Smoothing of the albedo ``rho`` (``I / l.Y`` of the coarse surface): wider than any furrow.
    band_albedo_sigma_mm : float
        Residual method: smoothing of the albedo the solve uses, estimated *outside* the bands
        (so it can follow blotches closely without absorbing the furrows).
    line_threshold : float
        Residual detector: centre lines whose line energy exceeds this many times its median over
        the face (hysteresis down to half of it). With ``valley_sign`` (whose energy has a lower
        median) 6.5 gives about the precision of 5 without it.
    min_line_contrast : float
        Residual detector: the threshold never falls below the energy of a line of this relative
        shading contrast (a clean, evenly lit face has no wrinkles, however low its median).
    min_length_mm : float
        Residual detector: shortest centre line kept.
    widths_mm : tuple of float
        Candidate furrow widths (profile standard deviations) of :func:`lifelike.detail.profile.fit_profiles`.
    max_depth_mm : float
        Largest depth a wrinkle may get (both methods).
    thesis_iterations, profile_iterations : int
        Gauss-Newton steps of the per-wrinkle depth scales (thesis) and profile depths (residual).
    working_px_per_mm : float
        Photos finer than this are solved on an integer-downsampled grid.
    segment_mm : float or None
        Residual method: each piece of this length of a centre line gets its own depth (a furrow
        fades toward its ends); ``None``: one depth per wrinkle.
    min_gain : float
        Residual method: a wrinkle is kept only if its depth lowers the photometric energy of its
        pixels by at least this fraction (``n_rejected`` counts the others).
    albedo_offset : float
        Residual method: largest relative albedo offset solved with each segment's depth (it takes
        the smooth part of the residual that the albedo estimate missed); 0 disables it.
    max_aspect : float
        Residual method: largest depth / width of a furrow profile (skin folds, not cuts).
    valley_sign : bool
        Residual detector: count only the part of each oriented answer a *valley* gives under the
        fitted light (odd answer of the sign ``-g.n`` predicts, ``g`` the light's image-plane
        gradient of ``log l.Y``; even answer of a dark line), so ridges and half of the texture's
        lines no longer reach the threshold (:func:`detect.line_energy`). Off by default: with
        ``line_threshold=6.5`` it finds 3x the wrinkles on the old man's photo, but its median depth
        error on the ICT scenes is 30 % (25 % is the issue's target; docs/DESIGN.md).
    grey_residual : bool
        Residual detector: detect lines in the grey shading residual left after the chromaticity
        regression of :func:`lifelike.detail.intrinsic.chroma_split` (pigment is not grey). Off: on
        the scan benchmark it found as many false valleys (docs/DESIGN.md, "Real skin").
    reliability_radius_mm : float or None
        Residual detector: weight the residual by :func:`lifelike.detail.intrinsic.reliability`
        (low where the coarse surface bends faster than this radius). Off by default (same record).
    """

    threshold: float = 0.25
    min_area_mm2: float = 4.0
    albedo_sigma_mm: float = 6.0
    band_albedo_sigma_mm: float = 2.5
    line_threshold: float = 5.0
    min_line_contrast: float = 0.01
    min_length_mm: float = 4.0
    widths_mm: tuple = (0.6, 0.9, 1.35, 2.0)
    max_depth_mm: float = 3.0
    thesis_iterations: int = 8
    profile_iterations: int = 3
    working_px_per_mm: float = 5.0
    segment_mm: float | None = 4.0
    min_gain: float = 0.05
    albedo_offset: float = 0.3
    max_aspect: float = 1.0
    valley_sign: bool = False
    grey_residual: bool = False
    reliability_radius_mm: float | None = None


@dataclass(frozen=True)
class DetailResult:
    """What the detail stage produced (full-resolution image space unless said otherwise).

    Attributes
    ----------
    method : str
    displacement : (h, w) float64
        ``dz`` added to the coarse depth, pixel units (positive = deeper); 0 off the wrinkles.
    depth : (h, w) float64
        Detailed depth (coarse + displacement; NaN where the surface does not cover).
    normals : (h, w, 3) float64
        Normals of the displaced surface.
    wrinkle_mask : (h, w) bool
        The pixels the wrinkles adjusted (the "wri" of Tables 2.1 and 2.2).
    detail_map : (h, w) float64
        DT of Eq. (2.8) in [-1, 1] (thesis); for the residual method ``-dz / max dz``.
    albedo : (h, w, 3) float32
        The albedo ``rho`` the method solved with; the coarse and detailed energies both use it.
    wrinkles : tuple of Wrinkle
    n_small : int
        Clusters dropped by the area threshold.
    n_dropped : int
        Of those, clusters of fewer than 3 pixels (cannot be modelled, section 2.4).
    n_rejected : int
        Wrinkles dropped because their depth did not lower the energy.
    energy_total_coarse, energy_total, energy_wrinkle_coarse, energy_wrinkle : float
        Eq. (2.10) as a mean over the face (``tot``) and the wrinkle pixels (``wri``).
    seconds : float
    working_factor : int
        Downsampling factor of the working grid.
    """

    method: str
    displacement: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    wrinkle_mask: np.ndarray
    detail_map: np.ndarray
    albedo: np.ndarray
    wrinkles: tuple = field(default_factory=tuple)
    n_small: int = 0
    n_dropped: int = 0
    n_rejected: int = 0
    energy_total_coarse: float = float("nan")
    energy_total: float = float("nan")
    energy_wrinkle_coarse: float = float("nan")
    energy_wrinkle: float = float("nan")
    seconds: float = 0.0
    working_factor: int = 1

    @property
    def n_wrinkles(self) -> int:
        return len(self.wrinkles)

    def summary(self) -> dict:
        """The ``result.json`` entry (Table 2.2 columns)."""
        return {
            "method": self.method, "nW": self.n_wrinkles, "dropped_small": self.n_small,
            "dropped_under_3_px": self.n_dropped, "rejected_no_energy_gain": self.n_rejected,
            "E_tot_coarse": self.energy_total_coarse, "E_tot": self.energy_total,
            "E_wri_coarse": self.energy_wrinkle_coarse, "E_wri": self.energy_wrinkle,
            "max_depth_px": float(np.max(self.displacement)) if self.displacement.size else 0.0,
            "seconds": self.seconds, "working_factor": self.working_factor,
        }


def _blur(a: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur, computed on an area-downsampled copy when ``sigma`` is large (same result
    to within the interpolation, and a hundred times cheaper at 8 x 15 px)."""
    k = max(1, int(sigma // 4))
    if k == 1:
        return cv2.GaussianBlur(a, (0, 0), sigma)
    h, w = a.shape[:2]
    small = cv2.resize(a, (max(w // k, 1), max(h // k, 1)), interpolation=cv2.INTER_AREA)
    return cv2.resize(cv2.GaussianBlur(small, (0, 0), sigma / k), (w, h), interpolation=cv2.INTER_LINEAR)


def _smooth(values: np.ndarray, weight: np.ndarray, sigma: float) -> np.ndarray:
    """Normalised Gaussian smoothing of ``values`` (h, w, c) using only pixels with ``weight``.

    Pixels far from any weighted pixel (inside a wide band) take the estimate of the smallest of
    ``2 sigma, 4 sigma, ...`` that reaches them, so holes are filled from their own surroundings.
    """
    w = weight.astype(np.float32)
    fallback = values[weight].mean(axis=0) if weight.any() else np.ones(values.shape[-1])
    out = np.broadcast_to(fallback, values.shape).astype(np.float64).copy()
    vw = (values * w[..., None]).astype(np.float32)
    for k in (8, 4, 2, 1):
        num = _blur(vw, k * sigma)
        den = _blur(w, k * sigma)[..., None]
        out = np.where(den > 0.05, num / np.maximum(den, 1e-6), out)
    return out


def _down(a: np.ndarray, f: int) -> np.ndarray:
    if f == 1:
        return a
    h, w = a.shape[0] // f * f, a.shape[1] // f * f
    return cv2.resize(np.ascontiguousarray(a[:h, :w]).astype(np.float32), (w // f, h // f),
                      interpolation=cv2.INTER_AREA).astype(np.float64)


def _up(a: np.ndarray, f: int, shape: tuple[int, int]) -> np.ndarray:
    if f == 1:
        return a
    big = cv2.resize(a.astype(np.float32), (a.shape[1] * f, a.shape[0] * f), interpolation=cv2.INTER_LINEAR)
    out = np.zeros(shape + a.shape[2:], np.float64)
    out[:big.shape[0], :big.shape[1]] = big
    return out


def _wrinkle(cluster: np.ndarray, swapped: bool, f: int) -> tuple[Wrinkle, dict]:
    full = cluster * f + (f - 1) // 2
    g = wrinkle_geometry(full, swapped)
    return Wrinkle(pixels=full, a=g["a"], b=g["b"], c=g["c"], swapped=swapped, centroid=g["centroid"],
                   height=g["h"], width=g["w"]), g


def recover_detail(photo_pixels: np.ndarray, surface: PixelSurface, lighting: Lighting, masks: FaceMasks, *,
                   hair_mask: np.ndarray | None = None, method: str = "residual",
                   options: DetailOptions = DetailOptions(), glasses_mask: np.ndarray | None = None) -> DetailResult:
    """Recover wrinkles and skin detail of one photo on its pixel-aligned coarse surface.

    Parameters
    ----------
    photo_pixels : (h, w, 3) float
        The photo, values in [0, 1].
    surface : PixelSurface
        The coarse surface at the photo's resolution.
    lighting : Lighting
        Fitted SH light (its ``coefficients``; the albedo is re-estimated here, see ``DetailResult``).
    masks : FaceMasks
        Regions: wrinkles are never sought in eyes, mouth, lips or brows.
    hair_mask : (h, w) bool, optional
        Hair (the hair stage's H): no wrinkles there.
    glasses_mask : (h, w) bool, optional
        Glasses frames (:func:`lifelike.face.glasses.detect_glasses`): no wrinkles there.
    method : {"residual", "thesis"}
    options : DetailOptions

    Returns
    -------
    DetailResult
    """
    t0 = time.perf_counter()
    if method not in METHODS:
        raise UsageError(f"unknown detail method {method!r}; use one of {', '.join(METHODS)}")
    pixels = np.asarray(photo_pixels)
    shape = surface.shape
    if pixels.shape != shape + (3,) or masks.face.shape != shape:
        raise ValueError(f"photo {pixels.shape}, surface {shape} and masks {masks.face.shape} must match")
    rows, cols = np.nonzero(surface.mask)
    if rows.size == 0:
        raise ValueError("the surface covers no face pixel")
    # work on the face's box only (plus a margin for the filters): the rest of the photo is not used
    m = int(np.ceil(12 * detect.px_per_mm(masks)))
    r0, r1 = max(rows.min() - m, 0), min(rows.max() + m + 1, shape[0])
    c0, c1 = max(cols.min() - m, 0), min(cols.max() + m + 1, shape[1])
    box = (slice(r0, r1), slice(c0, c1))
    crop = _recover(pixels[box], PixelSurface(depth=surface.depth[box], normals=surface.normals[box], mask=surface.mask[box]),
                    lighting, FaceMasks(*(getattr(masks, k)[box] for k in ("face", "eyes", "mouth", "brows", "lips"))),
                    None if hair_mask is None else np.asarray(hair_mask, bool)[box], method, options,
                    None if glasses_mask is None else np.asarray(glasses_mask, bool)[box])

    def paste(small, fill, dtype=None):
        out = np.full(shape + small.shape[2:], fill, dtype or small.dtype)
        out[box] = small
        return out

    dz = paste(crop.displacement, 0.0)
    normals = surface.normals.copy()
    normals[box] = crop.normals
    albedo = np.empty(shape + (3,), np.float32)
    albedo[:] = np.asarray(lighting.skin_albedo, np.float32)
    albedo[box] = crop.albedo
    result = replace(crop, displacement=dz, depth=surface.depth + dz, normals=normals,
                     wrinkle_mask=paste(crop.wrinkle_mask, False), detail_map=paste(crop.detail_map, 0.0),
                     albedo=albedo, wrinkles=tuple(_shifted(w, c0, r0) for w in crop.wrinkles),
                     seconds=time.perf_counter() - t0)
    logger.info("detail (%s): %d wrinkles, E_wri %.4g -> %.4g, %.2f s", method, result.n_wrinkles,
                result.energy_wrinkle_coarse, result.energy_wrinkle, result.seconds)
    return result


def _shifted(w: Wrinkle, dx: int, dy: int) -> Wrinkle:
    """The same wrinkle in a frame moved by ``(dx, dy)`` (Eq. (2.2)'s coefficients follow)."""
    du, dv = (dy, dx) if w.swapped else (dx, dy)
    return replace(w, pixels=w.pixels + np.array([dx, dy]), centroid=w.centroid + np.array([dx, dy], float),
                   b=w.b - 2 * w.a * du, c=w.a * du * du - w.b * du + w.c + dv)


def _fit_twice(img, rho, p0, q0, coef, seeds, allowed, widths, mm, options, allowed_mask):
    """:func:`profile.fit_profiles`, then again with the rejected centre lines removed.

    A line on a wide furrow's flank is rejected (its depth explains nothing), but in the first
    pass it held half of the furrow's pixels (each pixel belongs to its nearest line), so the true
    centre line got a profile too narrow and too shallow. Returns the second fit, indexed like
    ``seeds``, and which wrinkles it kept. The relief is drawn on ``allowed`` with gaps up to 2 mm
    closed (hair strands across a fold), within ``allowed_mask``.
    """
    kw = dict(widths=widths, iterations=options.profile_iterations, max_depth=options.max_depth_mm * mm,
              segment=None if options.segment_mm is None else options.segment_mm * mm, min_gain=options.min_gain,
              max_offset=options.albedo_offset, aspect=options.max_aspect,
              relief_region=ndi.binary_closing(allowed, iterations=max(1, int(round(mm)))) & allowed_mask)
    first = profile.fit_profiles(img, rho, p0, q0, coef, seeds, allowed, **kw)
    if first.kept.all() or not first.kept.any():
        return first, first.kept
    kept = np.flatnonzero(first.kept)
    renumber = np.full(first.kept.size + 1, -1, np.int64)
    renumber[kept] = np.arange(kept.size)
    second = profile.fit_profiles(img, rho, p0, q0, coef, renumber[seeds], allowed, **kw)
    back = np.append(kept, -1)

    def spread(values, fill=0.0):
        out = np.full(first.kept.size, fill, values.dtype)
        out[kept] = values
        return out

    fit = replace(second, owner=back[second.owner], centre=back[second.centre], depths=spread(second.depths),
                  widths=spread(second.widths), gains=spread(second.gains), energies=spread(second.energies),
                  shifts=spread(second.shifts), kept=spread(second.kept, False))
    return fit, fit.kept


def _recover(photo_pixels: np.ndarray, surface: PixelSurface, lighting: Lighting, masks: FaceMasks,
             hair_mask: np.ndarray | None, method: str, options: DetailOptions,
             glasses: np.ndarray | None = None) -> DetailResult:
    """:func:`recover_detail` on arrays already cropped to the face."""
    t0 = time.perf_counter()
    img_full = np.asarray(photo_pixels, np.float64)
    shape = surface.shape
    coef = np.asarray(lighting.coefficients, float)
    mm_full = detect.px_per_mm(masks)
    f = max(1, int(mm_full // options.working_px_per_mm))
    mm = mm_full / f
    glasses = detect.occluders(glasses, masks)
    allowed_full = detect.allowed_region(masks, glasses=glasses, hair_mask=hair_mask) & surface.mask
    p0f, q0f = gradients_from_normals(surface.normals)
    mask_full = surface.mask & (surface.normals[..., 2] < -0.05)

    img = np.stack([_down(img_full[..., c], f) for c in range(3)], axis=-1)
    p0, q0 = _down(p0f, f), _down(q0f, f)
    mask = _down(mask_full.astype(float), f) > 0.999
    allowed = (_down(allowed_full.astype(float), f) > 0.999) & mask
    s0 = shade_gradients(p0, q0, coef)
    ratio = img / np.maximum(s0, 1e-3)
    sigma_a = options.albedo_sigma_mm * mm
    rho0 = _smooth(ratio, mask, sigma_a)
    min_area = max(3, int(round(options.min_area_mm2 * mm * mm)))
    n_rejected = 0

    if method == "thesis":
        cand, x_dom = detect.derivative_candidates(img.mean(axis=2), allowed, threshold=options.threshold)
        found, n_small, n_dropped = detect.clusters(cand, min_area=min_area)
        labels = np.full(mask.shape, -1, np.int64)
        dt = np.zeros(mask.shape)
        fits = []
        for k, cl in enumerate(found):
            swapped = bool(np.mean(x_dom[cl[:, 1], cl[:, 0]]) > 0.5)
            g = wrinkle_geometry(cl, swapped)
            labels[cl[:, 1], cl[:, 0]] = k
            dt[cl[:, 1], cl[:, 0]] = detail_map_values(g["dP"], g["dC"], g["h"], g["w"])
            fits.append((cl, swapped))
        nz = -1.0 / np.sqrt(1 + p0 * p0 + q0 * q0)
        depths, gains = wrinkle_depths(img, rho0, p0, q0, coef, labels, nz * dt, mask,
                                       iterations=options.thesis_iterations, max_depth=options.max_depth_mm * mm)
        dz = np.where(labels >= 0, nz * np.append(depths, 0.0)[labels] * dt, 0.0)
        wrinkles = []
        for (cl, swapped), d_k, gain in zip(fits, depths, gains):
            wrinkles.append(replace(_wrinkle(cl, swapped, f)[0], depth=float(d_k) * f, energy_gain=float(gain)))
        wri = ndi.binary_dilation(labels >= 0, iterations=1) & mask
        detail = dt
        rho_e = rho0
    elif method == "intrinsic":
        dz, info = intrinsic.dense_relief(img, p0, q0, coef, allowed, mask, mm)
        valley = dz > 0.05 * mm  # deeper than 0.05 mm
        found, n_small, n_dropped = detect.clusters(valley, min_area=min_area)
        wrinkles = []
        for cl in found:
            span = np.ptp(cl, axis=0)
            wrinkles.append(replace(_wrinkle(cl, bool(span[1] > span[0]), f)[0],
                                    depth=float(dz[cl[:, 1], cl[:, 0]].max()) * f))
        wri = ndi.binary_dilation(valley, iterations=1) & allowed
        peak = float(np.max(np.abs(dz))) if dz.size else 0.0
        detail = -dz / peak if peak > 0 else np.zeros_like(dz)
        rho_e = rho0
    else:
        if options.grey_residual:
            # shading is grey, pigment is not: the part of the grey residual that the chromaticity
            # predicts is albedo (intrinsic.chroma_split), and so is what the coarse surface's bends explain
            e = np.where(mask[..., None], np.log(np.maximum(ratio, 1e-3) / np.maximum(rho0, 1e-3)), 0.0)
            residual, _ = intrinsic.chroma_split(e, allowed)
            residual = np.where(mask, residual, 0.0)
        else:
            residual = np.where(mask, (ratio / np.maximum(rho0, 1e-3) - 1.0).mean(axis=2), 0.0)
        if options.reliability_radius_mm:
            residual = residual * intrinsic.reliability(p0, q0, mm, options.reliability_radius_mm)
        spots = detect.spot_mask(residual, mask, mm)
        lg = None
        if options.valley_sign:
            s_, s_p, s_q = shade_jacobian(p0, q0, coef)
            lg = ((s_p / np.maximum(s_, 1e-3)).mean(axis=2), (s_q / np.maximum(s_, 1e-3)).mean(axis=2))
        energy, angle, centre, _, _ = detect.line_energy(np.where(spots, 0.0, residual), mm, light_gradient=lg)
        inner = ndi.binary_erosion(allowed, iterations=max(int(2 * mm), 1))
        level = float(np.median(energy[inner])) if inner.any() else 0.0
        # floor: a line of residual contrast `min_line_contrast` across the smallest filter's area
        level = max(level, options.min_line_contrast**2 * 20.0 * (0.7 * mm) ** 2 / options.line_threshold)
        ridges = detect.line_ridges(energy, angle, inner, high=options.line_threshold * level,
                                    low=0.5 * options.line_threshold * level, centre=centre)
        found, n_small, n_dropped = detect.clusters(ridges, min_area=max(3, int(round(options.min_length_mm * mm))))
        seeds = np.full(mask.shape, -1, np.int64)
        for k, cl in enumerate(found):
            seeds[cl[:, 1], cl[:, 0]] = k
        widths = tuple(w * mm for w in options.widths_mm)
        near = ndi.distance_transform_edt(seeds < 0) <= 2.5 * max(widths) if found else np.zeros(mask.shape, bool)
        rho1 = _smooth(ratio, mask & ~near & ~spots, options.band_albedo_sigma_mm * mm)
        no_hair = allowed if hair_mask is None else (
            _down((detect.allowed_region(masks, glasses=glasses) & surface.mask).astype(float), f) > 0.999) & mask
        fit, keep = _fit_twice(img, rho1, p0, q0, coef, seeds, allowed, widths, mm, options, no_hair)
        dz = fit.dz
        n_rejected = int(np.sum(~keep))
        wrinkles = []
        for k, cl in enumerate(found):
            if keep[k]:
                span = np.ptp(cl, axis=0)
                wrinkles.append(replace(_wrinkle(cl, bool(span[1] > span[0]), f)[0], depth=float(fit.depths[k]) * f,
                                        energy_gain=float(fit.gains[k])))
        dist = ndi.distance_transform_edt(fit.centre < 0) if found else np.full(mask.shape, np.inf)
        wri = (fit.owner >= 0) & np.append(keep, False)[fit.owner] & (dist <= 2.5 * np.append(fit.widths, 0.0)[fit.owner])
        peak = float(np.max(np.abs(dz))) if dz.size else 0.0
        detail = -dz / peak if peak > 0 else np.zeros_like(dz)
        # the albedo the depths were solved with: the per-segment offsets, softened by 1 mm
        rho_e = rho1 * cv2.GaussianBlur(fit.shade.astype(np.float32), (0, 0), max(mm, 0.5))[..., None]

    dz_full = np.where(mask_full, _up(dz, f, shape) * f, 0.0)
    wri_full = (_up(wri.astype(float), f, shape) > 0.5) & mask_full
    rho_full = np.clip(_up(rho_e, f, shape), 0.0, 1.0) if f > 1 else rho_e
    gx, gy = masked_gradient(dz_full, mask_full)
    normals = np.where(mask_full[..., None], normals_from_gradients(p0f + gx, q0f + gy), surface.normals)
    s_coarse = shade_gradients(p0f, q0f, coef)
    s_detail = shade_gradients(p0f + gx, q0f + gy, coef)
    result = DetailResult(
        method=method, displacement=dz_full, depth=surface.depth + dz_full, normals=normals,
        wrinkle_mask=wri_full, detail_map=np.where(mask_full, _up(detail, f, shape), 0.0),
        albedo=rho_full.astype(np.float32), wrinkles=tuple(wrinkles), n_small=n_small, n_dropped=n_dropped,
        n_rejected=n_rejected,
        energy_total_coarse=photometric_energy(img_full, rho_full, s_coarse, mask_full),
        energy_total=photometric_energy(img_full, rho_full, s_detail, mask_full),
        energy_wrinkle_coarse=photometric_energy(img_full, rho_full, s_coarse, wri_full),
        energy_wrinkle=photometric_energy(img_full, rho_full, s_detail, wri_full),
        seconds=time.perf_counter() - t0, working_factor=f,
    )
    return result
