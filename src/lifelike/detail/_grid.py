"""The detail stage's working grid, shared by its three methods (:mod:`lifelike.detail.recover`).

Photos finer than ``working_px_per_mm`` are solved on an area-downsampled copy (an integer factor),
and the method's answer is upsampled back, so the cost of the stage stays flat with resolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lifelike.detail import detect
from lifelike.detail._shading import gradients_from_normals, shade_gradients
from lifelike.detail.model import Wrinkle, wrinkle_geometry
from lifelike.types import FaceMasks, Lighting, PixelSurface

__all__ = ["WorkingGrid", "MethodResult", "working_grid", "blur", "smooth", "down", "up", "grid_wrinkle",
           "runs_down", "relief_detail_map"]


def blur(a: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur, computed on an area-downsampled copy when ``sigma`` is large (same result
    to within the interpolation, and a hundred times cheaper at 8 x 15 px)."""
    k = max(1, int(sigma // 4))
    if k == 1:
        return cv2.GaussianBlur(a, (0, 0), sigma)
    h, w = a.shape[:2]
    small = cv2.resize(a, (max(w // k, 1), max(h // k, 1)), interpolation=cv2.INTER_AREA)
    return cv2.resize(cv2.GaussianBlur(small, (0, 0), sigma / k), (w, h), interpolation=cv2.INTER_LINEAR)


def smooth(values: np.ndarray, weight: np.ndarray, sigma: float) -> np.ndarray:
    """Normalised Gaussian smoothing of ``values`` (h, w, c) using only pixels with ``weight``.

    Pixels far from any weighted pixel (inside a wide band) take the estimate of the smallest of
    ``2 sigma, 4 sigma, ...`` that reaches them, so holes are filled from their own surroundings.
    """
    w = weight.astype(np.float32)
    fallback = values[weight].mean(axis=0) if weight.any() else np.ones(values.shape[-1])
    out = np.broadcast_to(fallback, values.shape).astype(np.float64).copy()
    vw = (values * w[..., None]).astype(np.float32)
    for k in (8, 4, 2, 1):
        num = blur(vw, k * sigma)
        den = blur(w, k * sigma)[..., None]
        out = np.where(den > 0.05, num / np.maximum(den, 1e-6), out)
    return out


def down(a: np.ndarray, f: int) -> np.ndarray:
    if f == 1:
        return a
    h, w = a.shape[0] // f * f, a.shape[1] // f * f
    return cv2.resize(np.ascontiguousarray(a[:h, :w]).astype(np.float32), (w // f, h // f),
                      interpolation=cv2.INTER_AREA).astype(np.float64)


def up(a: np.ndarray, f: int, shape: tuple[int, int]) -> np.ndarray:
    if f == 1:
        return a
    big = cv2.resize(a.astype(np.float32), (a.shape[1] * f, a.shape[0] * f), interpolation=cv2.INTER_LINEAR)
    out = np.zeros(shape + a.shape[2:], np.float64)
    out[:big.shape[0], :big.shape[1]] = big
    return out


def grid_wrinkle(cluster: np.ndarray, swapped: bool, f: int, **measured) -> Wrinkle:
    """The wrinkle of a working-grid cluster, fitted on its full-resolution pixels (``f`` the factor)."""
    full = cluster * f + (f - 1) // 2
    g = wrinkle_geometry(full, swapped)
    return Wrinkle(pixels=full, a=g.a, b=g.b, c=g.c, swapped=swapped, centroid=g.centroid,
                   height=g.height, width=g.width, **measured)


def runs_down(cluster: np.ndarray) -> bool:
    """A cluster taller than wide is fitted as ``x = f(y)`` (Eq. (2.2) with the axes swapped)."""
    span = np.ptp(cluster, axis=0)
    return bool(span[1] > span[0])


@dataclass(frozen=True)
class WorkingGrid:
    """The face crop as every method starts from it: full resolution and the working grid.

    ``photo``, ``p0_full``, ``q0_full``, ``mask_full`` and ``occluders`` are full-resolution (the
    crop); the others are on the working grid, ``factor`` times coarser, ``mm`` pixels per mm.
    ``ratio`` is ``I / S`` of the coarse surface, ``albedo`` its wide smoothing (``rho``).
    """

    photo: np.ndarray
    p0_full: np.ndarray
    q0_full: np.ndarray
    mask_full: np.ndarray
    occluders: np.ndarray | None
    coefficients: np.ndarray
    factor: int
    mm: float
    pixels: np.ndarray
    p0: np.ndarray
    q0: np.ndarray
    mask: np.ndarray
    allowed: np.ndarray
    ratio: np.ndarray
    albedo: np.ndarray
    min_area: int


@dataclass(frozen=True)
class MethodResult:
    """What one method found on the working grid (the fields of :class:`DetailResult` it decides)."""

    displacement: np.ndarray
    wrinkle_mask: np.ndarray
    detail_map: np.ndarray
    albedo: np.ndarray
    wrinkles: tuple
    n_small: int
    n_dropped: int
    n_rejected: int = 0


def working_grid(photo_pixels: np.ndarray, surface: PixelSurface, lighting: Lighting, masks: FaceMasks,
                 hair_mask: np.ndarray | None, glasses: np.ndarray | None, *, working_px_per_mm: float,
                 albedo_sigma_mm: float, min_area_mm2: float, region: tuple | None = None) -> WorkingGrid:
    """The crop's arrays on the working grid of at most ``working_px_per_mm`` (an integer factor coarser).

    ``glasses`` are the detector's frames (:func:`lifelike.detail.detect.occluders` adds the ring
    where frames run); wrinkles are sought only in the allowed region (:func:`detect.allowed_region`).
    ``region``: ``(px_per_mm, allowed, occluders)`` decided on the whole photo, for a crop whose
    masks no longer tell the face's width (the forehead pass, :mod:`lifelike.detail.forehead`).
    """
    img_full = np.asarray(photo_pixels, np.float64)
    coef = np.asarray(lighting.coefficients, float)
    if region is None:
        mm_full = detect.px_per_mm(masks)
        glasses = detect.occluders(glasses, masks, img_full)
        allowed_full = detect.allowed_region(masks, glasses=glasses, hair_mask=hair_mask) & surface.mask
    else:
        mm_full, allowed_full, glasses = region
    f = max(1, int(mm_full // working_px_per_mm))
    mm = mm_full / f
    p0f, q0f = gradients_from_normals(surface.normals)
    mask_full = surface.mask & (surface.normals[..., 2] < -0.05)
    img = np.stack([down(img_full[..., c], f) for c in range(3)], axis=-1)
    p0, q0 = down(p0f, f), down(q0f, f)
    mask = down(mask_full.astype(float), f) > 0.999
    allowed = (down(allowed_full.astype(float), f) > 0.999) & mask
    ratio = img / np.maximum(shade_gradients(p0, q0, coef), 1e-3)
    return WorkingGrid(photo=img_full, p0_full=p0f, q0_full=q0f, mask_full=mask_full, occluders=glasses,
                        coefficients=coef, factor=f, mm=mm, pixels=img, p0=p0, q0=q0, mask=mask, allowed=allowed,
                        ratio=ratio, albedo=smooth(ratio, mask, albedo_sigma_mm * mm),
                        min_area=max(3, int(round(min_area_mm2 * mm * mm))))


def relief_detail_map(dz: np.ndarray) -> np.ndarray:
    """``-dz / max |dz|``: the detail map of the methods that solve a relief rather than DT."""
    peak = float(np.max(np.abs(dz))) if dz.size else 0.0
    return -dz / peak if peak > 0 else np.zeros_like(dz)
