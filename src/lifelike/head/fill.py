"""Filling a hole in the skin with the skin's colour and its grain.

A smooth inpainting (Telea's fast marching, a membrane) fills a hole with the mean of its border:
on a face it leaves a flat, textureless patch, and a pale one where the border is lit by a lens.
:func:`fill_skin` splits the fill in two bands, both read only from the skin pixels around the hole:

* the **low frequencies** by a push-pull interpolation (a normalised convolution on an image
  pyramid): each level averages the skin pixels it covers, the hole takes the coarsest level that
  reaches it, blended up level by level, so its colour is the skin's around it (not a lens's glare
  or an eye's white, which are not skin);
* the **grain** (the lightness minus its Gaussian blur: pores, fine wrinkles) of the skin band just
  beyond the hole, mirrored into it across the nearest border (folded back and forth within the
  band, so a deep pixel still reads skin next to the border), ramped in over a few pixels from the
  border; a mirrored pixel that is not skin (a brow, hair, the background) adds no grain.

With a ``shade`` image (the lighting's shading ``l . Y(n)`` of Eq. (2.1) on the coarse surface,
section 2.3), the low frequencies follow the shading the skin would have in the hole: each
channel is fitted on the skin around it as ``a + b * shade`` (:func:`_shading_fit`), and the
push-pull interpolates only what that leaves (the skin's own colour changes); a hole across the
eye sockets is then as shaded as they are, not the mean of the lit forehead and cheeks round it.

No randomness: the same image and masks give the same bytes.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from lifelike.render.sh import shading

__all__ = ["fill_skin", "fill_skin_box", "inpaint_box"]


def _push_pull(image: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``image`` ((h, w, c) float32) interpolated from the pixels where ``weight`` ((h, w)) > 0."""
    values, weights = [image * weight[..., None]], [weight.astype(np.float32)]
    while min(weights[-1].shape) > 2:
        weights.append(cv2.pyrDown(weights[-1]))
        values.append(cv2.pyrDown(values[-1]).reshape(*weights[-1].shape, -1))
    colour = values[-1] / np.maximum(weights[-1], 1e-6)[..., None]
    for v, w in zip(values[-2::-1], weights[-2::-1]):
        up = cv2.pyrUp(colour, dstsize=(w.shape[1], w.shape[0])).reshape(w.shape[0], w.shape[1], -1)
        alpha = np.clip(w * 2.0, 0.0, 1.0)[..., None]
        colour = alpha * (v / np.maximum(w, 1e-6)[..., None]) + (1 - alpha) * up
    return colour


def _mirrored(hole: np.ndarray, skin: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each pixel of ``hole``: the pixel mirrored across the hole's nearest border, folded back
    and forth within ``band`` px of the border (ys, xs), whether it is ``skin``, and its depth (px)."""
    depth, (ny, nx) = distance_transform_edt(hole, return_indices=True)
    hy, hx = np.nonzero(hole)
    d = depth[hy, hx]
    qy, qx = ny[hy, hx], nx[hy, hx]
    folded = np.mod(d, 2 * band)
    folded = np.where(folded > band, 2 * band - folded, folded)
    scale = folded / np.maximum(d, 1e-6)
    ry = np.clip(np.rint(qy + (qy - hy) * scale), 0, hole.shape[0] - 1).astype(np.intp)
    rx = np.clip(np.rint(qx + (qx - hx) * scale), 0, hole.shape[1] - 1).astype(np.intp)
    ok = skin[ry, rx] & ~hole[ry, rx]
    if ok.any() and not ok.all():
        # a pixel whose mirror is not skin reads the mirror of its nearest pixel whose mirror is,
        # shifted by the offset between the two (a translated copy: the grain stays coherent)
        good = np.zeros(hole.shape, bool)
        good[hy[ok], hx[ok]] = True
        my, mx = np.full(hole.shape, -1, np.intp), np.full(hole.shape, -1, np.intp)
        my[hy, hx], mx[hy, hx] = ry, rx
        _, (gy, gx) = distance_transform_edt(~good, return_indices=True)
        oy, ox = gy[hy[~ok], hx[~ok]], gx[hy[~ok], hx[~ok]]
        ty = np.clip(my[oy, ox] + hy[~ok] - oy, 0, hole.shape[0] - 1)
        tx = np.clip(mx[oy, ox] + hx[~ok] - ox, 0, hole.shape[1] - 1)
        ry[~ok], rx[~ok] = ty, tx
        ok = skin[ry, rx] & ~hole[ry, rx]
    return (ry, rx), ok, d


def _shading_fit(image: np.ndarray, shade: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(h, w, c) float32: per channel ``a + b * shade`` fitted to ``image`` by weighted least squares
    on the pixels where ``weight`` > 0, refitted once without those beyond 2.5 robust standard
    deviations (a strand, a shadow's edge); ``b`` kept >= 0 (the skin is not darker where lit: a
    negative slope leaves the weighted mean)."""
    out = np.empty(image.shape, np.float32)
    on = weight > 0
    for c in range(image.shape[2]):
        x, y, w = shade[..., c][on].astype(np.float64), image[..., c][on].astype(np.float64), weight[on]
        keep = np.ones(x.shape, bool)
        for _ in range(2):
            # the weighted line in closed form (plain sums: no threaded BLAS, the same bytes in every worker)
            xm, ym = np.average(x[keep], weights=w[keep]), np.average(y[keep], weights=w[keep])
            dx = x[keep] - xm
            b = max(float(np.sum(w[keep] * dx * (y[keep] - ym)) / max(np.sum(w[keep] * dx * dx), 1e-12)), 0.0)
            r = y - ym - b * (x - xm)
            keep = np.abs(r) <= 2.5 * 1.4826 * max(float(np.median(np.abs(r[keep]))), 1e-6)
        out[..., c] = ym + b * (shade[..., c] - xm)
    return out


def _limited(shaded: np.ndarray, flat: np.ndarray, ring: np.ndarray, k: float) -> np.ndarray:
    """``shaded`` kept within ``k`` robust standard deviations (per channel) of the ``ring``'s colours
    of ``flat``: where the coarse surface's shading is deeper or brighter than the skin round the hole
    shows (a socket deeper than the face's, the temples beyond the surface), the fill does not leave
    the skin's own range round its interpolated colour."""
    spread = 1.4826 * np.median(np.abs(ring - np.median(ring, axis=0)), axis=0)
    limit = (k * np.maximum(spread, 1e-6)).astype(np.float32)
    return flat + np.clip(shaded - flat, -limit, limit)


def fill_skin(image: np.ndarray, hole: np.ndarray, skin: np.ndarray, grain_sigma: float, band: float,
              ramp: float = 3.0, shade: np.ndarray | None = None, shade_limit: float | None = 1.0) -> np.ndarray:
    """``image`` with ``hole`` filled from the ``skin`` pixels: their colour, smooth, and their grain.

    Parameters
    ----------
    image : (h, w, c) float
    hole : (h, w) bool
        The pixels to fill.
    skin : (h, w) bool or float
        The pixels the fill may read, or their weights in [0, 1] (the hole's pixels are never read;
        the grain is read where the weight is at least 0.5).
    grain_sigma : float
        Gaussian sigma (px) that separates the grain (the image minus its blur) from the colour.
    band : float
        Width (px) of the skin band beyond the hole's border whose grain is mirrored into it.
    ramp : float
        Distance (px) from the hole's border over which the grain comes in.
    shade : (h, w, c) float, optional
        The lighting's shading at every pixel (hole included): the colour is fitted to it on the
        skin and the push-pull interpolates the rest (module docstring).
    shade_limit : float or None
        The shaded colour departs from the skin's own (the push-pull without the shading) by at most
        this many robust standard deviations of the skin's colour round the hole (None: no limit).

    Returns
    -------
    (h, w, c) float32: a copy of ``image``, changed only in ``hole``.
    """
    if image.ndim != 3 or image.shape[:2] != hole.shape or hole.shape != skin.shape:
        raise ValueError("image must be (h, w, c) and the masks (h, w)")
    out = np.array(image, np.float32, copy=True)
    weight = np.where(hole, 0.0, np.clip(skin, 0.0, 1.0)).astype(np.float32)
    source = weight >= 0.5
    if not hole.any() or not source.any():
        return out
    if shade is None:
        colour = _push_pull(out, weight)
    else:
        shaded = _shading_fit(out, shade, weight)
        colour = shaded + _push_pull(out - shaded, weight)
        if shade_limit is not None:
            colour = _limited(colour, _push_pull(out, weight), out[source], shade_limit)
    # the grain of the lightness only, the same in every channel: a mirrored speck of another
    # colour (a lash, a nose pad's shadow) reads as a stain, one of the skin's own shade does not
    grey = out.mean(axis=2)
    grain = (grey - cv2.GaussianBlur(grey, (0, 0), grain_sigma, borderType=cv2.BORDER_REFLECT))[..., None]
    # a strand's or a frame's edge the skin test let through is not grain: values beyond 2
    # robust standard deviations of the skin's grain are clipped, those beyond 3 and their halo not read
    spread = 2.0 * 1.4826 * float(np.median(np.abs(grain[source])))
    reach = 2 * int(np.ceil(grain_sigma)) + 1
    edges = cv2.dilate((np.abs(grain[..., 0]) > 1.5 * spread).astype(np.uint8),
                       cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (reach, reach))) > 0
    (ry, rx), ok, depth = _mirrored(hole, source & ~edges, band)
    ramped = (np.clip(depth / ramp, 0.0, 1.0) * ok)[:, None]
    out[hole] = colour[hole] + ramped * np.clip(grain[ry, rx], -spread, spread)
    return out


def fill_skin_box(images: list[np.ndarray], hole: np.ndarray, skin: np.ndarray, pad: int, grain_sigma: float,
                  band: float, ramp: float = 3.0, shades: list | None = None,
                  shade_limit: float | None = 1.0) -> list[np.ndarray]:
    """:func:`fill_skin` of each of ``images`` on ``hole``'s box grown by ``pad`` px, each clipped to
    its own range on the box; the images are copied, not changed. ``shades``: one ``shade`` (or
    None) per image, each (h, w, 3) or a callable of the box ``(y0, y1, x0, x1)`` giving its crop."""
    outs = [np.array(i, np.float32, copy=True) for i in images]
    ys, xs = np.nonzero(hole)
    if ys.size == 0:
        return outs
    h, w = hole.shape
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, h)
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, w)
    m, s = hole[y0:y1, x0:x1], np.asarray(skin, np.float32)[y0:y1, x0:x1]
    for out, shade in zip(outs, shades or [None] * len(outs)):
        crop = out[y0:y1, x0:x1]
        if callable(shade):
            shade = shade((y0, y1, x0, x1))
        elif shade is not None:
            shade = shade[y0:y1, x0:x1]
        filled = fill_skin(crop, m, s, grain_sigma, band, ramp, shade, shade_limit)
        crop[m] = np.clip(filled[m], 0.0, max(float(crop.max()), 0.0))
    return outs


def surface_shading(surface, coefficients: np.ndarray):
    """A callable of a box ``(y0, y1, x0, x1)`` giving the shading ``l . Y(n)`` (Eq. (2.1), (h, w, 3)
    float32) of ``surface``'s normals on it; off the surface's mask (the temples beyond the face,
    where a frame's corners run) the surface's shading interpolated by push-pull."""
    def box(b):
        y0, y1, x0, x1 = b
        on = surface.mask[y0:y1, x0:x1]
        shade = shading(surface.normals[y0:y1, x0:x1], coefficients).astype(np.float32)
        if on.all() or not on.any():
            return shade
        return np.where(on[..., None], shade, _push_pull(shade, on.astype(np.float32)))
    return box


def inpaint_box(image: np.ndarray, mask: np.ndarray, radius: int) -> np.ndarray:
    """``image`` (float, (h, w, 3)) with ``mask`` filled by Telea's method, worked on the mask's box
    (the fill when no skin model could be fitted: nothing then tells skin from the background)."""
    ys, xs = np.nonzero(mask)
    pad = 3 * radius + 2
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, mask.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, mask.shape[1])
    out = np.array(image, np.float32, copy=True)
    m = mask[y0:y1, x0:x1]
    crop = out[y0:y1, x0:x1]
    # OpenCV inpaints 8-bit colour images in one pass; the crop's own range keeps the albedo's
    # (which may exceed 1) within the 256 levels the texture is saved with anyway
    top = max(float(crop.max()), 1e-6)
    filled = cv2.inpaint(np.clip(crop / top * 255 + 0.5, 0, 255).astype(np.uint8), m.astype(np.uint8), radius,
                         cv2.INPAINT_TELEA).astype(np.float32) * (top / 255)
    crop[m] = filled[m]
    return out
