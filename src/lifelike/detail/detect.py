"""Where wrinkles may be and where they are: section 2.4.1 and the residual-valley detector.

* :func:`allowed_region`: the face mask minus eyes, mouth, lips, brows, glasses frames and hair.
* :func:`derivative_candidates`: the thesis's detector, ``|dI/dx|`` and ``|dI/dy|`` above a
  threshold, keeping the dominant direction per pixel (the axis swap of section 2.4.2).
* :func:`spot_mask` and :func:`line_energy`: the default detector works on the *shading residual*
  (the photo against the coarse mesh lit by the fitted light and albedo). Compact isotropic spots in
  it (pores, freckles, moles) are albedo; elongated odd/even line patterns are furrows.
* :func:`clusters`: 8-connected components with an area threshold.
* :func:`mole_mask`: dark compact blobs 1-4 mm across in the photo (the forehead pass fills them in).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage as ndi
from skimage.feature import hessian_matrix, hessian_matrix_eigvals

from lifelike.face.regions import grow_mask
from lifelike.types import FaceMasks

__all__ = ["allowed_region", "occluders", "frame_ring", "frame_lines", "derivative_candidates", "spot_mask", "mole_mask", "line_energy", "line_ridges", "clusters",
           "px_per_mm", "face_down"]

_EIGHT = np.ones((3, 3), bool)


def px_per_mm(masks: FaceMasks) -> float:
    """Image scale from the face region's width (a face is about 140 mm across its oval)."""
    cols = np.flatnonzero(masks.face.any(axis=0))
    return max((cols[-1] - cols[0] + 1) / 140.0, 0.5) if cols.size else 1.0


def frame_ring(masks: FaceMasks, *, inner_mm: float = 2.0, outer_mm: float = 20.0, arm_mm: float = 5.0,
               rise_mm: float = 10.0, drop_mm: float = 15.0) -> np.ndarray:
    """Where the frames of glasses run: ``inner_mm`` to ``outer_mm`` around each eye; the eyes also
    carried ``rise_mm`` up and, beside the nose, ``drop_mm`` down the face before growing (lenses are
    taller than the eyes and sit lower: the lower rims of large frames lay up to 35 mm below the lids,
    an aviator's top bar 30 mm above them; below the eyes, the nose between their inner corners
    carries no frame, its flanks are skin); and, for the temple arms, the rows within ``arm_mm`` of the eyes out to the face's
    edge; not the eyes or brows."""
    mm = px_per_mm(masks)
    inner = ndi.binary_dilation(masks.eyes, iterations=max(int(inner_mm * mm), 1))
    down = face_down(masks)
    outer = grow_mask(masks.eyes, outer_mm * mm)
    outer |= grow_mask(_moved(masks.eyes, -down * rise_mm * mm), outer_mm * mm)
    outer |= grow_mask(_moved(masks.eyes, down * drop_mm * mm), outer_mm * mm) & ~_nose_strip(masks, down)
    rows = np.flatnonzero(masks.eyes.any(axis=1))
    arms = np.zeros_like(outer)
    if rows.size:
        pad = int(arm_mm * mm)
        arms[max(rows[0] - pad, 0):rows[-1] + pad + 1] = True
    return (outer | arms) & ~inner & ~masks.brows & masks.face


def face_down(masks: FaceMasks) -> np.ndarray:
    """Unit (x, y) image direction from the eyes to the mouth (straight down when either is missing)."""
    if not masks.eyes.any() or not masks.mouth.any():
        return np.array([0.0, 1.0])
    ey, ex = np.nonzero(masks.eyes)
    my, mx = np.nonzero(masks.mouth)
    d = np.array([mx.mean() - ex.mean(), my.mean() - ey.mean()])
    n = float(np.hypot(*d))
    return d / n if n > 0 else np.array([0.0, 1.0])


def _nose_strip(masks: FaceMasks, down: np.ndarray) -> np.ndarray:
    """Pixels between the two eyes' inner corners, across the face (the whole image height)."""
    lab, n = ndi.label(masks.eyes)
    if n < 2:
        return np.zeros(masks.eyes.shape, bool)
    rows, cols = np.indices(masks.eyes.shape)
    ey, ex = np.nonzero(masks.eyes)
    across = (cols - ex.mean()) * down[1] - (rows - ey.mean()) * down[0]
    sizes = np.bincount(lab.ravel())[1:]
    inner = [np.abs(across[lab == k]).min() for k in np.argsort(sizes)[-2:] + 1]
    return np.abs(across) < min(inner)


def _moved(mask: np.ndarray, shift_xy: np.ndarray) -> np.ndarray:
    """``mask`` translated by ``shift_xy`` pixels (rounded), empty where it leaves the image."""
    dx, dy = (int(round(v)) for v in shift_xy)
    out = np.zeros_like(mask)
    h, w = mask.shape
    out[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = mask[max(-dy, 0):h - max(dy, 0),
                                                                      max(-dx, 0):w - max(dx, 0)]
    return out


def frame_lines(pixels: np.ndarray, frames: np.ndarray, masks: FaceMasks, *, contrast: float = 0.1,
                scale_mm: float = 1.2, reach_mm: float = 60.0, grow_mm: float = 1.5) -> np.ndarray:
    """The rest of a frame the detector's mask touches, traced along the photo's thin lines (the
    allowed region of section 2.4.1 leaves out section 3.8's eyeglasses wherever they run).

    A frame is one connected object (rims, bridge, nose pads, top bar, temple arms), drawn in the
    photo as thin lines much darker or brighter than the skin beside them; the detector's mask
    (``frames``) holds only part of it (its rim paths sit inside large round lenses, the nose pads
    and an aviator's top bar are not in it). Thin lines are the pixels whose log luminance lies more
    than ``contrast`` off its Gaussian surroundings of ``scale_mm``; those 8-connected to the frame
    mask (grown by 1 mm), within ``reach_mm`` of the eyes, are the frame, grown by ``grow_mm``.

    Parameters
    ----------
    pixels : (h, w, 3) float in [0, 1]
    frames : (h, w) bool
    masks : FaceMasks

    Returns
    -------
    (h, w) bool
    """
    mm = px_per_mm(masks)
    lum = np.log(np.maximum(np.asarray(pixels, np.float32).mean(axis=2), 1e-3))
    thin = np.abs(lum - cv2.GaussianBlur(lum, (0, 0), max(scale_mm * mm, 1.0))) > contrast
    thin &= grow_mask(masks.eyes, reach_mm * mm)
    lab, _ = ndi.label(thin, _EIGHT)
    touched = np.unique(lab[thin & grow_mask(frames, max(mm, 1.0))])
    traced = np.isin(lab, touched[touched > 0])
    return grow_mask(traced, grow_mm * mm) if traced.any() else traced


def occluders(frames: np.ndarray | None, masks: FaceMasks, pixels: np.ndarray | None = None) -> np.ndarray:
    """Glasses frames (clear and tinted) the detail solve must not read as relief: the one place the
    detail stage asks for them.

    ``frames`` is the frame mask of :func:`lifelike.face.glasses.detect_glasses`, empty or None when
    the face wears no glasses. A frame mask misses pieces (the lower rims of clear glasses over the
    cheek), and those pieces became valleys; so where there are glasses the whole :func:`frame_ring`
    around both eyes is occluded too, and, given the photo's ``pixels``, the frame's thin lines
    connected to the mask (:func:`frame_lines`), wherever they run.

    Parameters
    ----------
    frames : (h, w) bool or None
    masks : FaceMasks
    pixels : (h, w, 3) float in [0, 1], optional

    Returns
    -------
    (h, w) bool
    """
    if frames is None or not np.any(frames):
        return np.zeros(masks.face.shape, bool)
    frames = np.asarray(frames, bool)
    out = frames | frame_ring(masks)
    return out if pixels is None else out | frame_lines(pixels, frames, masks)


def allowed_region(masks: FaceMasks, *, glasses: np.ndarray | None = None, hair_mask: np.ndarray | None = None,
                   margin_mm: float = 1.5) -> np.ndarray:
    """Face pixels where wrinkles may be detected: not eyes, mouth, lips, brows, glasses or hair.

    Eyes, mouth and brows are grown by ``margin_mm`` (their contours are edges, not wrinkles).
    """
    grow = max(int(round(margin_mm * px_per_mm(masks))), 1)
    blocked = ndi.binary_dilation(masks.eyes | masks.mouth | masks.lips | masks.brows, iterations=grow)
    if glasses is not None:
        blocked |= glasses
    if hair_mask is not None:
        blocked |= np.asarray(hair_mask, bool)
    return masks.face & ~blocked


def derivative_candidates(gray: np.ndarray, region: np.ndarray, *, threshold: float = 0.25,
                          sigma: float = 1.0, min_contrast: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """Section 2.4.1: pixels whose image derivative in x or y exceeds ``threshold``.

    Normalisation (the thesis gives 0.25 without one): derivatives of the Gaussian-smoothed grey
    image (``sigma`` px) divided by the 99th percentile of ``max(|Ix|, |Iy|)`` over ``region``, so
    0.25 means "a quarter of the strongest edges of this face" whatever its contrast. The
    percentile is floored at ``min_contrast`` (image units per pixel), so a smooth, evenly lit face
    whose strongest "edges" are sensor noise gives no candidates.

    Returns
    -------
    candidates : (h, w) bool
    x_dominant : (h, w) bool
        ``|Ix| > |Iy|`` per pixel (the basis of the axis swap).
    """
    g = ndi.gaussian_filter(np.asarray(gray, float), sigma)
    iy, ix = np.gradient(g)
    # the derivative's support must lie inside the region: the region's own border is no wrinkle
    region = ndi.binary_erosion(region, iterations=int(2 * sigma) + 2)
    ax, ay = np.abs(ix), np.abs(iy)
    peak = np.maximum(ax, ay)
    scale = float(np.percentile(peak[region], 99)) if np.any(region) else 1.0
    scale = max(scale, min_contrast)
    cand = region & ((ax / scale > threshold) | (ay / scale > threshold))
    return cand, ax > ay


def _robust_noise(vals: np.ndarray) -> float:
    """1.4826 MAD of ``vals``: the noise level the blob tests compare against."""
    return 1.4826 * float(np.median(np.abs(vals - np.median(vals)))) + 1e-6


def spot_mask(residual: np.ndarray, region: np.ndarray, mm: float) -> np.ndarray:
    """Compact isotropic blobs of the shading residual (pores, freckles, moles): albedo, not relief.

    A blob has two Hessian eigenvalues of the same sign and similar size at some scale (0.4, 0.8
    and 1.6 mm); a furrow has one. Blobs stronger than the residual's robust noise level are kept,
    grown by half a millimetre.
    """
    vals = residual[region]
    if vals.size == 0:
        return np.zeros(residual.shape, bool)
    noise = _robust_noise(vals)
    spot = np.zeros(residual.shape, bool)
    for s in (0.4 * mm, 0.8 * mm, 1.6 * mm):
        l1, l2 = hessian_matrix_eigvals(hessian_matrix(residual, sigma=max(s, 0.7), order="rc",
                                                       use_gaussian_derivatives=True))
        s2 = max(s, 0.7) ** 2
        iso = np.where(l1 * l2 > 0, np.minimum(np.abs(l1), np.abs(l2)), 0.0) * s2
        aniso = np.abs(np.abs(l1) - np.abs(l2)) * s2
        spot |= (iso > 2 * aniso) & (iso > noise)
    return ndi.binary_dilation(spot, iterations=max(1, int(0.5 * mm))) & region


def mole_mask(pixels: np.ndarray, region: np.ndarray, mm: float, *, scales_mm=(1.0, 2.0), grow_mm: float = 1.0,
              strength: float = 3.0) -> np.ndarray:
    """Moles: dark compact blobs of the photo's luminance 1-4 mm across, albedo a furrow profile
    must not explain (a valley fitted through one gets its full depth there, section 2.4.2's
    albedo / shading split). :func:`spot_mask`'s test at ``scales_mm`` on the luminance against
    its own 3 mm blur, dark only, above ``strength`` times its robust noise; grown by ``grow_mm``."""
    lum = np.asarray(pixels, np.float64).mean(axis=2)
    base = ndi.gaussian_filter(np.where(region, lum, 0.0), 3 * mm) / np.maximum(
        ndi.gaussian_filter(region.astype(float), 3 * mm), 1e-6)
    rel = np.where(region, lum / np.maximum(base, 1e-3) - 1.0, 0.0)
    vals = rel[region]
    if vals.size == 0:
        return np.zeros(region.shape, bool)
    noise = _robust_noise(vals)
    mole = np.zeros(region.shape, bool)
    for s in scales_mm:
        sig = max(s * mm, 0.7)
        l1, l2 = hessian_matrix_eigvals(hessian_matrix(rel, sigma=sig, order="rc", use_gaussian_derivatives=True))
        iso = np.where((l1 > 0) & (l2 > 0), np.minimum(l1, l2), 0.0) * sig**2  # dark centre: both curvatures up
        mole |= (iso > 2 * np.abs(l1 - l2) * sig**2) & (iso > strength * noise)
    return ndi.binary_dilation(mole, iterations=max(1, int(grow_mm * mm))) & region


def _line_bank(sigma: float, n_orient: int = 8, elongation: float = 3.0):
    """Odd (first-derivative) and even (second-derivative) line filters, long along the line."""
    half = int(np.ceil(3 * elongation * sigma))
    u = np.arange(-half, half + 1, dtype=float)
    xx, yy = np.meshgrid(u, u)
    for th in np.arange(n_orient) * np.pi / n_orient:
        along = xx * np.cos(th) + yy * np.sin(th)
        across = -xx * np.sin(th) + yy * np.cos(th)
        env = np.exp(-0.5 * (along / (elongation * sigma)) ** 2 - 0.5 * (across / sigma) ** 2)
        odd = env * across
        even = env * (across**2 / sigma**2 - 1)
        odd -= odd.mean()
        even -= even.mean()
        yield (odd / np.linalg.norm(odd)).astype(np.float32), (even / np.linalg.norm(even)).astype(np.float32)


def line_energy(residual: np.ndarray, mm: float, *, scales_mm=(0.7, 1.2, 2.0)):
    """Oriented quadrature energy ``odd^2 + even^2``, the maximum over 8 orientations and 2 scales.

    A furrow under a directional light leaves an odd (dark/bright) pattern across it, under a
    frontal one an even (dark) line; the filters are three times longer than wide, so compact
    spots answer far less than lines.

    Returns
    -------
    energy : (h, w) float64
    angle : (h, w) float64
        Direction *along* the line of the strongest answer, radians in [0, pi).
    centre : (h, w) float64
        The strongest odd answer alone, squared: its maximum across a line is the furrow's centre
        under a directional light (the quadrature energy peaks on the flanks when the scales differ).
    """
    r = np.asarray(residual, np.float32)
    best = np.zeros(r.shape, np.float32)
    centre = np.zeros(r.shape, np.float32)
    angle = np.zeros(r.shape, np.float64)
    n_orient = 8
    for s in scales_mm:
        for k, (odd, even) in enumerate(_line_bank(max(s * mm, 0.8), n_orient)):
            o = cv2.filter2D(r, -1, odd, borderType=cv2.BORDER_REFLECT)
            e = cv2.filter2D(r, -1, even, borderType=cv2.BORDER_REFLECT)
            oo = o * o
            np.maximum(centre, oo, out=centre)
            en = oo + e * e
            angle[en > best] = k * np.pi / n_orient
            np.maximum(best, en, out=best)
    return best.astype(np.float64), angle, centre.astype(np.float64)


def line_ridges(energy: np.ndarray, angle: np.ndarray, region: np.ndarray, *, high: float, low: float,
                centre: np.ndarray | None = None) -> np.ndarray:
    """Centre lines of the furrows: non-maximum suppression across each line, then hysteresis.

    A pixel is kept when its energy is a maximum along the normal of its line direction (its two
    neighbours that way are not stronger) and it is connected to a pixel above ``high`` through
    pixels above ``low`` (Canny's rule applied to line energy). The maximum is taken of ``centre``
    when given (see :func:`line_energy`), the thresholds apply to ``energy``.
    """
    h, w = energy.shape
    nx = np.rint(-np.sin(angle)).astype(int)
    ny = np.rint(np.cos(angle)).astype(int)
    rows, cols = np.mgrid[0:h, 0:w]
    c = energy if centre is None else centre

    def at(dr, dc):
        return c[np.clip(rows + dr, 0, h - 1), np.clip(cols + dc, 0, w - 1)]
    peak = (c >= at(ny, nx)) & (c >= at(-ny, -nx)) & region
    weak = peak & (energy > low)
    lab, n = ndi.label(weak, _EIGHT)
    if n == 0:
        return weak
    strong = np.zeros(n + 1, bool)
    strong[np.unique(lab[weak & (energy > high)])] = True
    strong[0] = False
    return strong[lab]


def clusters(candidates: np.ndarray, *, min_area: int) -> tuple[list[np.ndarray], int, int]:
    """8-connected clusters of candidate pixels (section 2.4.1).

    Returns
    -------
    kept : list of (R, 2) int64 ``(col, row)`` arrays, clusters with at least ``min_area`` pixels,
        in raster order of their first pixel (deterministic).
    n_small : int
        Clusters dropped by the area threshold.
    n_unmodelable : int
        Of those, clusters with fewer than 3 pixels (the thesis's limit: no parabola through them).
    """
    lab, n = ndi.label(candidates, _EIGHT)
    if n == 0:
        return [], 0, 0
    order = np.argsort(lab.ravel(), kind="stable")
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    w = candidates.shape[1]
    kept = []
    for k in range(1, n + 1):
        if sizes[k] >= min_area:
            flat = order[starts[k]:starts[k + 1]]
            kept.append(np.column_stack([flat % w, flat // w]).astype(np.int64))
    return kept, int(np.sum(sizes[1:] < min_area)), int(np.sum(sizes[1:] < 3))
