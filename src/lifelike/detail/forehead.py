"""The forehead's own detail pass: the forehead up to the hairline in the detail region (section 2.4).

The landmark oval stops a few centimetres above the brows; the face surface is carried beyond it
(:func:`lifelike.face.coarse.extended_surface`) and this pass looks for wrinkles on the forehead,
above the brows, up to the hairline, with the forehead's own line statistics:

* *Why a pass of its own.* The residual detector's hysteresis is a multiple of the median line
  energy over its region (:func:`lifelike.detail.recover._furrow_lines`). Over the whole oval that
  median is set by the lower face (the coarse surface's shape errors beside the nose and mouth, the
  stubble): on 028 it is 5.2, the threshold 26, and the forehead lines' energy peaks at 21, under it,
  while the forehead's own median is 1.1. Here the same rule (``line_threshold`` times the median,
  the same contrast floor) runs on the forehead's pixels alone: the threshold follows the forehead's
  own noise, not the lower face's.
* *The oval stays as it was.* The pass runs after the oval's and on its own crop; its relief is
  faded in over ``fade_mm`` inside the forehead zone and composed with the oval's by the maximum (as
  the residual method composes its profiles), so below the zone every pixel of the oval keeps the
  oval pass's depth, normal, albedo and wrinkle mask bit for bit.
* *Moles are albedo.* The pass runs on the photo with the moles
  (:func:`lifelike.detail.detect.mole_mask`) filled in from around them, and gives them back to the
  albedo: a valley fitted along a line through a mole takes its full depth there (Eq. (2.10) is
  lowered most by explaining the dark spot as shading).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from scipy import ndimage as ndi

from lifelike.detail import detect
from lifelike.detail._shading import (gradients_from_normals, masked_gradient, normals_from_gradients,
                                      photometric_energy, shade_gradients)
from lifelike.detail.recover import DetailOptions, DetailResult, _recover, _shifted, recover_detail
from lifelike.types import FaceMasks, Lighting, PixelSurface

__all__ = ["forehead_zone", "recover_forehead", "recover_face"]


def forehead_zone(masks: FaceMasks) -> np.ndarray:
    """Pixels above the brows: above the top of the brows' band (``masks.brows``) at the same place
    across the face, in the face's own frame (up = mouth to eyes), the top interpolated between the
    brows and held beyond their tails; a tilted head's forehead is still the band above its brows,
    and the lines just over an arched brow's tail are in it. Across, it stops at the eyes' outer
    corners (when the masks hold eyes).

    Returns
    -------
    (h, w) bool
        Empty when the masks hold no brows.
    """
    if not masks.brows.any():
        return np.zeros(masks.face.shape, bool)
    down = detect.face_down(masks)
    rows, cols = np.indices(masks.face.shape)
    height = -(cols * down[0] + rows * down[1])  # up the face
    across = cols * down[1] - rows * down[0]
    a, h = np.round(across[masks.brows]).astype(np.int64), height[masks.brows]
    order = np.argsort(a)
    a, h = a[order], h[order]
    bins, first = np.unique(a, return_index=True)
    top = np.maximum.reduceat(h, first)
    zone = height > np.interp(across, bins, top)
    if masks.eyes.any():  # between the eyes' outer corners: the temples turn away, where the coarse
        eyes = across[masks.eyes]  # surface's shape errors shade like lines (furrow-free ICT faces)
        zone &= (across >= eyes.min()) & (across <= eyes.max())
    return zone


def recover_forehead(photo_pixels: np.ndarray, oval_surface: PixelSurface, oval: DetailResult, face: PixelSurface,
                     lighting: Lighting, masks: FaceMasks, *,
                     hair_mask: np.ndarray | None = None, glasses_mask: np.ndarray | None = None,
                     method: str = "residual", options: DetailOptions = DetailOptions(),
                     fade_mm: float = 2.0, hairline_mm: float = 4.0) -> DetailResult:
    """The oval's detail (``oval``, :func:`lifelike.detail.recover_detail` on ``oval_surface``) with
    the forehead's wrinkles added, on the whole face surface ``face``.

    Parameters
    ----------
    photo_pixels : (h, w, 3) float
    oval_surface : PixelSurface
        The landmark oval's coarse surface ``oval`` was solved on.
    oval : DetailResult
    face : PixelSurface
        The coarse surface with the forehead and cheeks beyond the oval
        (:func:`lifelike.face.coarse.extended_surface`; equal to ``oval_surface`` on its mask).
    lighting, masks, hair_mask, glasses_mask, method, options
        As for :func:`lifelike.detail.recover_detail`.
    fade_mm : float
        The forehead's relief fades in over this distance inside the zone's lower edge.
    hairline_mm : float
        No wrinkle is sought this close to the surface's edge (the hairline, the photo's border).

    Returns
    -------
    DetailResult
        Its arrays cover ``face``; equal to ``oval``'s below the forehead zone.
    """
    t0 = time.perf_counter()
    pixels = np.asarray(photo_pixels)
    shape = face.shape
    mm = detect.px_per_mm(masks)
    zone = forehead_zone(masks) & face.mask
    whole = replace(masks, face=face.mask)  # the frame ring and the margins reach the new skin
    occluders = detect.occluders(glasses_mask, whole, pixels)
    if not zone.any():
        return _over_face(oval, face, oval_surface, time.perf_counter() - t0)
    rows, cols = np.nonzero(zone)
    m = int(np.ceil(12 * mm))
    box = (slice(max(rows.min() - m, 0), min(rows.max() + m + 1, shape[0])),
           slice(max(cols.min() - m, 0), min(cols.max() + m + 1, shape[1])))
    # off the hairline and the photo's border: the skin mask's edge is a band, the step from skin
    # to hair a line
    free = detect.allowed_region(whole, glasses=occluders) & zone
    free[box] &= ndi.distance_transform_edt(np.pad(face.mask[box], 1))[1:-1, 1:-1] > hairline_mm * mm
    allowed = free if hair_mask is None else free & ~np.asarray(hair_mask, bool)
    if not allowed.any():
        return _over_face(oval, face, oval_surface, time.perf_counter() - t0)
    crop_masks = FaceMasks(*(getattr(whole, k)[box] for k in ("face", "eyes", "mouth", "brows", "lips")))
    crop_surface = PixelSurface(depth=face.depth[box], normals=face.normals[box], mask=face.mask[box])
    # moles filled in from around them before the pass (a valley fitted through one takes its full
    # depth there: wrinkle-free ICT faces), given back to the albedo after it
    moles = detect.mole_mask(pixels[box], face.mask[box], mm)
    filled = _filled(pixels[box], moles, mm)
    crop = _recover(filled, crop_surface, lighting, crop_masks,
                    None if hair_mask is None else np.asarray(hair_mask, bool)[box], method, options,
                    region=(mm, allowed[box], occluders[box], free[box]))
    if moles.any():
        ratio = np.where(moles[..., None], pixels[box] / np.maximum(filled, 1e-3), 1.0)
        crop = replace(crop, albedo=np.clip(crop.albedo * ratio, 0.0, 1.0).astype(crop.albedo.dtype))
    # 0 on the zone's edge pixels, so the central differences below the zone see no change
    fade = np.clip((ndi.distance_transform_edt(zone[box]) - 1.0) / max(fade_mm * mm, 1.0), 0.0, 1.0)
    return _merged(pixels, oval, oval_surface, face, lighting, crop, box, fade, zone, t0)


def recover_face(photo_pixels: np.ndarray, oval_surface: PixelSurface, face: PixelSurface, lighting: Lighting,
                 masks: FaceMasks, **options) -> tuple[DetailResult, DetailResult]:
    """The detail stage on the whole face surface: :func:`lifelike.detail.recover_detail` on the
    landmark oval, then :func:`recover_forehead` on ``face``. Returns ``(the oval's result, the
    face's)``; keywords as for :func:`recover_forehead` (``fade_mm`` and ``hairline_mm`` aside)."""
    oval = recover_detail(photo_pixels, oval_surface, lighting, masks, **options)
    return oval, recover_forehead(photo_pixels, oval_surface, oval, face, lighting, masks, **options)


def _filled(pixels: np.ndarray, holes: np.ndarray, mm: float) -> np.ndarray:
    """``pixels`` with ``holes`` filled by the normalised 1.5 mm blur of the pixels around them."""
    if not holes.any():
        return pixels
    keep = (~holes).astype(np.float64)
    sigma = max(1.5 * mm, 1.0)
    near = ndi.gaussian_filter(keep, sigma)
    out = np.array(pixels, np.float64)
    for c in range(out.shape[2]):
        fill = ndi.gaussian_filter(out[..., c] * keep, sigma) / np.maximum(near, 1e-6)
        out[..., c] = np.where(holes, fill, out[..., c])
    return out.astype(np.asarray(pixels).dtype)


def _over_face(oval: DetailResult, face: PixelSurface, oval_surface: PixelSurface, seconds: float) -> DetailResult:
    """``oval`` carried onto ``face``: the new pixels keep the coarse depth and normals."""
    new = face.mask & ~oval_surface.mask
    return replace(oval, depth=np.where(new, face.depth, oval.depth),
                   normals=np.where(new[..., None], face.normals, oval.normals), seconds=oval.seconds + seconds)


def _merged(pixels: np.ndarray, oval: DetailResult, oval_surface: PixelSurface, face: PixelSurface, lighting: Lighting,
            crop: DetailResult, box: tuple, fade: np.ndarray, zone: np.ndarray, t0: float) -> DetailResult:
    """The oval's result and the forehead pass's ``crop`` (at ``box``) composed by their maximum
    depth; normals, albedo and Eq. (2.10)'s energies where the forehead changed them."""
    dz = oval.displacement.copy()
    added = np.zeros(face.shape, bool)
    fore = crop.displacement * fade
    added[box] = fore > dz[box]
    dz[box] = np.maximum(dz[box], fore)
    new = face.mask & ~oval_surface.mask
    # normals again where the depth or its central differences changed (inside the zone: its edge
    # pixels keep their depth) and on the new skin
    redo = ((ndi.binary_dilation(added) & zone) | new) & face.mask
    p0, q0 = gradients_from_normals(face.normals)
    gx, gy = masked_gradient(dz, face.mask)
    normals = oval.normals.copy()
    normals[redo] = normals_from_gradients(p0[redo] + gx[redo], q0[redo] + gy[redo])
    wri = oval.wrinkle_mask.copy()
    wri[box] |= crop.wrinkle_mask & (fade > 0)
    albedo = oval.albedo.copy()
    taken = np.zeros(face.shape, bool)
    taken[box] = (fade > 0) & face.mask[box]
    taken &= ~oval.wrinkle_mask
    albedo[taken] = crop.albedo[taken[box]]
    detail_map = oval.detail_map.copy()
    detail_map[added] = -dz[added] / max(float(dz.max()), 1e-12)
    r0, c0 = box[0].start, box[1].start
    extra = tuple(_shifted(w, c0, r0) for w in crop.wrinkles
                  if np.mean(oval.wrinkle_mask[w.pixels[:, 1] + r0, w.pixels[:, 0] + c0]) < 0.5)
    energies = _energies(pixels, albedo, p0, q0, gx, gy, lighting.coefficients, face.mask, wri)
    return replace(oval, displacement=dz, depth=face.depth + dz, normals=normals, wrinkle_mask=wri,
                   detail_map=detail_map, albedo=albedo, wrinkles=oval.wrinkles + extra,
                   n_small=oval.n_small + crop.n_small, n_dropped=oval.n_dropped + crop.n_dropped,
                   n_rejected=oval.n_rejected + crop.n_rejected, **energies,
                   seconds=oval.seconds + time.perf_counter() - t0)


def _energies(pixels, albedo, p0, q0, gx, gy, coefficients, mask, wri) -> dict:
    """Eq. (2.10) as means over the face (``tot``) and the wrinkles (``wri``), coarse and detailed,
    on the face's box."""
    rows, cols = np.nonzero(mask)
    b = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    img, rho, m, w = np.asarray(pixels[b], np.float64), albedo[b], mask[b], wri[b] & mask[b]
    coarse = shade_gradients(p0[b], q0[b], coefficients)
    detailed = shade_gradients(p0[b] + gx[b], q0[b] + gy[b], coefficients)
    return {"energy_total_coarse": photometric_energy(img, rho, coarse, m),
            "energy_total": photometric_energy(img, rho, detailed, m),
            "energy_wrinkle_coarse": photometric_energy(img, rho, coarse, w),
            "energy_wrinkle": photometric_energy(img, rho, detailed, w)}
