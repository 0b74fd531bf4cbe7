"""The detail stage: wrinkles into the pixel-aligned surface (thesis chapter 2, Algorithm 1).

Three methods, selected by ``method``:

``"thesis"``
    Section 2.4-2.5 as written: derivative detection (2.4.1), a parabola per cluster (2.4.2), the
    detail map DT (Eq. (2.8)) and one depth scale per wrinkle (Eqs. (2.9)-(2.10)).
``"residual"`` (default)
    Measured better (docs/design/detail.md, "Default method"): furrows are found as
    elongated line patterns of the *shading residual* (compact spots in it are albedo), their
    centre lines by non-maximum suppression, and each gets a valley profile (a depth per 4 mm of
    line, one width, a small lateral shift, :mod:`lifelike.detail.profile`) fitted to Eq. (2.10)
    with an albedo estimated outside the furrows; a wrinkle whose depth lowers its pixels' energy
    by less than 5 % is dropped, and the others are fitted again without the dropped lines.
``"intrinsic"``
    Dense relief of the whole wrinkle band (:mod:`lifelike.detail.intrinsic`): the grey part of the
    shading residual that its chromaticity does not predict, turned into a gradient field by the
    linearised Eq. (2.1) and integrated (Poisson). Measured better on a real head scan, worse on the
    synthetic furrows' depth (docs/design/detail.md, "Method intrinsic").

All three run on a working grid of at most ``DetailOptions.working_px_per_mm`` (larger photos are area-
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
from lifelike.detail._grid import (MethodResult, WorkingGrid, down, grid_wrinkle, relief_detail_map, runs_down, smooth,
                                   up, working_grid)
from lifelike.detail._shading import masked_gradient, normals_from_gradients, photometric_energy, shade_gradients
from lifelike.detail.model import Wrinkle, wrinkle_geometry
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
        the face (hysteresis down to half of it).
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
    method : {"residual", "thesis", "intrinsic"}
    options : DetailOptions

    Returns
    -------
    DetailResult
    """
    t0 = time.perf_counter()
    if method not in METHODS:
        raise UsageError(f"method must be one of {', '.join(METHODS)}, got {method!r}", parameters=("method",))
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


def _fit_twice(grid: WorkingGrid, albedo: np.ndarray, seeds: np.ndarray, widths: tuple[float, ...],
               options: DetailOptions, hair_free: np.ndarray):
    """:func:`profile.fit_profiles`, then again with the rejected centre lines removed.

    A line on a wide furrow's flank is rejected (its depth explains nothing), but in the first
    pass it held half of the furrow's pixels (each pixel belongs to its nearest line), so the true
    centre line got a profile too narrow and too shallow. Returns the second fit, indexed like
    ``seeds``, and which wrinkles it kept. The relief is drawn on the allowed region with gaps up
    to 2 mm closed (hair strands across a fold), within ``hair_free``.
    """
    mm, allowed = grid.mm, grid.allowed
    kw = dict(widths=widths, iterations=options.profile_iterations, max_depth=options.max_depth_mm * mm,
              segment=None if options.segment_mm is None else options.segment_mm * mm, min_gain=options.min_gain,
              max_offset=options.albedo_offset, aspect=options.max_aspect,
              relief_region=ndi.binary_closing(allowed, iterations=max(1, int(round(mm)))) & hair_free)
    surface = (grid.pixels, albedo, grid.p0, grid.q0, grid.coefficients)
    first = profile.fit_profiles(*surface, seeds, allowed, **kw)
    if first.kept.all() or not first.kept.any():
        return first, first.kept
    kept = np.flatnonzero(first.kept)
    renumber = np.full(first.kept.size + 1, -1, np.int64)
    renumber[kept] = np.arange(kept.size)
    second = profile.fit_profiles(*surface, renumber[seeds], allowed, **kw)
    back = np.append(kept, -1)

    def spread(values, fill=0.0):
        out = np.full(first.kept.size, fill, values.dtype)
        out[kept] = values
        return out

    fit = replace(second, owner=back[second.owner], centre=back[second.centre], depths=spread(second.depths),
                  widths=spread(second.widths), gains=spread(second.gains), energies=spread(second.energies),
                  shifts=spread(second.shifts), kept=spread(second.kept, False))
    return fit, fit.kept


def _thesis_method(grid: WorkingGrid, options: DetailOptions) -> MethodResult:
    """Sections 2.4-2.5: derivative clusters, DT (Eq. (2.8)), one depth per wrinkle (Eqs. (2.9)-(2.10))."""
    mask, p0, q0 = grid.mask, grid.p0, grid.q0
    cand, x_dom = detect.derivative_candidates(grid.pixels.mean(axis=2), grid.allowed, threshold=options.threshold)
    found, n_small, n_dropped = detect.clusters(cand, min_area=grid.min_area)
    labels = np.full(mask.shape, -1, np.int64)
    dt = np.zeros(mask.shape)
    fits = []
    for k, cl in enumerate(found):
        swapped = bool(np.mean(x_dom[cl[:, 1], cl[:, 0]]) > 0.5)
        labels[cl[:, 1], cl[:, 0]] = k
        dt[cl[:, 1], cl[:, 0]] = wrinkle_geometry(cl, swapped).detail_map()
        fits.append((cl, swapped))
    nz = -1.0 / np.sqrt(1 + p0 * p0 + q0 * q0)
    depths, gains = wrinkle_depths(grid.pixels, grid.albedo, p0, q0, grid.coefficients, labels, nz * dt, mask,
                                   iterations=options.thesis_iterations, max_depth=options.max_depth_mm * grid.mm)
    dz = np.where(labels >= 0, nz * np.append(depths, 0.0)[labels] * dt, 0.0)
    wrinkles = tuple(grid_wrinkle(cl, swapped, grid.factor, depth=float(d_k) * grid.factor, energy_gain=float(gain))
                     for (cl, swapped), d_k, gain in zip(fits, depths, gains))
    return MethodResult(displacement=dz, wrinkle_mask=ndi.binary_dilation(labels >= 0, iterations=1) & mask,
                  detail_map=dt, albedo=grid.albedo, wrinkles=wrinkles, n_small=n_small, n_dropped=n_dropped)


def _intrinsic_method(grid: WorkingGrid) -> MethodResult:
    """Dense relief of the wrinkle band (:func:`lifelike.detail.intrinsic.dense_relief`); its valleys
    deeper than 0.05 mm are the wrinkles."""
    dz = intrinsic.dense_relief(grid.pixels, grid.p0, grid.q0, grid.coefficients, grid.allowed, grid.mask,
                                grid.mm).dz
    valley = dz > 0.05 * grid.mm
    found, n_small, n_dropped = detect.clusters(valley, min_area=grid.min_area)
    wrinkles = tuple(grid_wrinkle(cl, runs_down(cl), grid.factor, depth=float(dz[cl[:, 1], cl[:, 0]].max()) * grid.factor)
                     for cl in found)
    return MethodResult(displacement=dz, wrinkle_mask=ndi.binary_dilation(valley, iterations=1) & grid.allowed,
                  detail_map=relief_detail_map(dz), albedo=grid.albedo, wrinkles=wrinkles, n_small=n_small,
                  n_dropped=n_dropped)


def _shading_residual(grid: WorkingGrid) -> np.ndarray:
    """The relative shading residual ``I / (rho S) - 1`` the residual detector looks for lines in."""
    return np.where(grid.mask, (grid.ratio / np.maximum(grid.albedo, 1e-3) - 1.0).mean(axis=2), 0.0)


def _furrow_lines(grid: WorkingGrid, options: DetailOptions, residual: np.ndarray, spots: np.ndarray):
    """Centre lines of the residual's elongated patterns (spots left out): ``detect.clusters`` of them."""
    mm = grid.mm
    energy, angle, centre = detect.line_energy(np.where(spots, 0.0, residual), mm)
    inner = ndi.binary_erosion(grid.allowed, iterations=max(int(2 * mm), 1))
    level = float(np.median(energy[inner])) if inner.any() else 0.0
    # floor: a line of residual contrast `min_line_contrast` across the smallest filter's area
    level = max(level, options.min_line_contrast**2 * 20.0 * (0.7 * mm) ** 2 / options.line_threshold)
    ridges = detect.line_ridges(energy, angle, inner, high=options.line_threshold * level,
                                low=0.5 * options.line_threshold * level, centre=centre)
    return detect.clusters(ridges, min_area=max(3, int(round(options.min_length_mm * mm))))


def _residual_method(grid: WorkingGrid, options: DetailOptions, hair_free: np.ndarray) -> MethodResult:
    """Furrow profiles along the residual's line patterns (:mod:`lifelike.detail.profile`), the
    relief drawn within ``hair_free`` (working grid)."""
    mask, mm = grid.mask, grid.mm
    residual = _shading_residual(grid)
    spots = detect.spot_mask(residual, mask, mm)
    found, n_small, n_dropped = _furrow_lines(grid, options, residual, spots)
    seeds = np.full(mask.shape, -1, np.int64)
    for k, cl in enumerate(found):
        seeds[cl[:, 1], cl[:, 0]] = k
    widths = tuple(w * mm for w in options.widths_mm)
    near = ndi.distance_transform_edt(seeds < 0) <= 2.5 * max(widths) if found else np.zeros(mask.shape, bool)
    rho1 = smooth(grid.ratio, mask & ~near & ~spots, options.band_albedo_sigma_mm * mm)
    fit, keep = _fit_twice(grid, rho1, seeds, widths, options, hair_free)
    wrinkles = tuple(grid_wrinkle(cl, runs_down(cl), grid.factor, depth=float(fit.depths[k]) * grid.factor,
                              energy_gain=float(fit.gains[k]))
                     for k, cl in enumerate(found) if keep[k])
    dist = ndi.distance_transform_edt(fit.centre < 0) if found else np.full(mask.shape, np.inf)
    wri = (fit.owner >= 0) & np.append(keep, False)[fit.owner] & (dist <= 2.5 * np.append(fit.widths, 0.0)[fit.owner])
    # the albedo the depths were solved with: the per-segment offsets, softened by 1 mm
    rho_e = rho1 * cv2.GaussianBlur(fit.shade.astype(np.float32), (0, 0), max(mm, 0.5))[..., None]
    return MethodResult(displacement=fit.dz, wrinkle_mask=wri, detail_map=relief_detail_map(fit.dz), albedo=rho_e,
                  wrinkles=wrinkles, n_small=n_small, n_dropped=n_dropped, n_rejected=int(np.sum(~keep)))


def _hair_free(grid: WorkingGrid, masks: FaceMasks, surface_mask: np.ndarray, hair_mask: np.ndarray | None):
    """Where the residual method draws relief: the allowed region without the hair exclusion (working grid)."""
    if hair_mask is None:
        return grid.allowed
    no_hair = detect.allowed_region(masks, glasses=grid.occluders) & surface_mask
    return (down(no_hair.astype(float), grid.factor) > 0.999) & grid.mask


def _recover(photo_pixels: np.ndarray, surface: PixelSurface, lighting: Lighting, masks: FaceMasks,
             hair_mask: np.ndarray | None, method: str, options: DetailOptions,
             glasses: np.ndarray | None = None, region: tuple | None = None) -> DetailResult:
    """:func:`recover_detail` on arrays already cropped to the face; ``region``: ``(px_per_mm,
    allowed, occluders, relief region)`` decided on the whole photo (the forehead pass)."""
    t0 = time.perf_counter()
    grid = working_grid(photo_pixels, surface, lighting, masks, hair_mask, glasses,
                        working_px_per_mm=options.working_px_per_mm, albedo_sigma_mm=options.albedo_sigma_mm,
                        min_area_mm2=options.min_area_mm2, region=None if region is None else region[:3])
    if method == "thesis":
        found = _thesis_method(grid, options)
    elif method == "intrinsic":
        found = _intrinsic_method(grid)
    else:
        free = (_hair_free(grid, masks, surface.mask, hair_mask) if region is None
                else (down(region[3].astype(float), grid.factor) > 0.999) & grid.mask)
        found = _residual_method(grid, options, free)
    return _full_resolution(grid, found, surface, method, t0)


def _full_resolution(grid: WorkingGrid, found: MethodResult, surface: PixelSurface, method: str, t0: float) -> DetailResult:
    """The method's working-grid answer upsampled to the crop, with its normals and Eq. (2.10) energies."""
    f, shape, mask_full, coef = grid.factor, surface.shape, grid.mask_full, grid.coefficients
    p0f, q0f, img_full = grid.p0_full, grid.q0_full, grid.photo
    dz_full = np.where(mask_full, up(found.displacement, f, shape) * f, 0.0)
    wri_full = (up(found.wrinkle_mask.astype(float), f, shape) > 0.5) & mask_full
    rho_full = np.clip(up(found.albedo, f, shape), 0.0, 1.0) if f > 1 else found.albedo
    gx, gy = masked_gradient(dz_full, mask_full)
    normals = np.where(mask_full[..., None], normals_from_gradients(p0f + gx, q0f + gy), surface.normals)
    s_coarse = shade_gradients(p0f, q0f, coef)
    s_detail = shade_gradients(p0f + gx, q0f + gy, coef)
    return DetailResult(
        method=method, displacement=dz_full, depth=surface.depth + dz_full, normals=normals,
        wrinkle_mask=wri_full, detail_map=np.where(mask_full, up(found.detail_map, f, shape), 0.0),
        albedo=rho_full.astype(np.float32), wrinkles=found.wrinkles, n_small=found.n_small,
        n_dropped=found.n_dropped, n_rejected=found.n_rejected,
        energy_total_coarse=photometric_energy(img_full, rho_full, s_coarse, mask_full),
        energy_total=photometric_energy(img_full, rho_full, s_detail, mask_full),
        energy_wrinkle_coarse=photometric_energy(img_full, rho_full, s_coarse, wri_full),
        energy_wrinkle=photometric_energy(img_full, rho_full, s_detail, wri_full),
        seconds=time.perf_counter() - t0, working_factor=f,
    )
