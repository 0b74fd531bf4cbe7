"""What the glasses leave round their mask: the eyes kept, the frame's left-over pixels taken.

The glasses detector's mask and the frame searches of :mod:`lifelike.head.texture` leave pieces of
a frame beside the mask: a dark rim between a lens and the lash line, a clear plastic frame's lit
top edge, a glossy arm's glare at the temple. Filled with skin all round, these stay as dark or
light marks on the head (thesis section 5.5: the texture is the photo's skin). Two rules:

* :func:`eye_guard`: the eyes seen through clear lenses are the eyes, not glasses: the eye
  opening, grown by a lash's length on the upper lid's side and by a lid margin below, is never
  filled and never searched;
* :func:`leftover_patches`: pixels near the mask whose lightness departs from the skin's *local*
  lightness (a normalised convolution of the skin ring round the mask: it follows the shading, the
  lit forehead above, the cheeks below) by more than a few robust standard deviations of the
  ring's own departures, connected to the mask, join it: a left-over is a mark that touches the
  glasses and that the skin round them does not have.
"""

from __future__ import annotations

import cv2
import numpy as np

from lifelike.face.regions import grow_mask as _within

__all__ = ["eye_guard", "leftover_patches", "local_lightness"]

#: The eye corners (MediaPipe) of each eye: outer, inner.
_CORNERS = ((33, 133), (263, 362))


def eye_guard(masks, landmarks, lashes: float = 0.012, lids: float = 0.004) -> np.ndarray:
    """(h, w) bool: the eyes grown by ``lashes`` of the face size above each eye's corner line (the
    upper lashes, the longer ones) and by ``lids`` below it (the lower lid's margin)."""
    face = landmarks.face_size
    eyes = masks.eyes
    small, big = _within(eyes, int(round(lids * face))), _within(eyes, int(round(lashes * face)))
    p = landmarks.points[:, :2]
    up = p[10] - p[152]
    up = up / max(float(np.linalg.norm(up)), 1e-9)
    h, w = eyes.shape
    yy, xx = np.mgrid[0:h, 0:w]
    centres = [0.5 * (p[a] + p[b]) for a, b in _CORNERS]
    across = centres[1] - centres[0]
    # each pixel belongs to the nearer eye (the bisector between the eyes' centres)
    second = (xx - 0.5 * (centres[0][0] + centres[1][0])) * across[0] + (yy - 0.5 * (centres[0][1] + centres[1][1])) * across[1] > 0
    upper = np.zeros((h, w), bool)
    for i, (a, b) in enumerate(_CORNERS):
        mine = second if i else ~second
        upper |= mine & ((xx - centres[i][0]) * up[0] + (yy - centres[i][1]) * up[1] > 0)
    return small | (big & upper)


def local_lightness(lightness: np.ndarray, source: np.ndarray, sigma: float) -> np.ndarray:
    """(h, w) float32: ``lightness`` averaged over the ``source`` pixels with Gaussian weights
    (``sigma`` px) and normalised by the weights; where no source is near, the average over 2 and
    4 times ``sigma``, then the sources' median (hair above the glasses, the face's edge)."""
    h, w = lightness.shape
    # worked on the image shrunk to a quarter of sigma per pixel (the averages are smooth)
    shrink = max(1.0, sigma / 4.0)
    size = (max(int(round(w / shrink)), 1), max(int(round(h / shrink)), 1))
    weight = cv2.resize(source.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    values = cv2.resize(np.where(source, lightness, 0.0).astype(np.float32), size, interpolation=cv2.INTER_AREA)
    local = np.full(weight.shape, float(np.median(lightness[source])) if source.any() else 0.0, np.float32)
    for scale in (4.0, 2.0, 1.0):
        total = cv2.GaussianBlur(weight, (0, 0), scale * sigma / shrink)
        wide = cv2.GaussianBlur(values, (0, 0), scale * sigma / shrink) / np.maximum(total, 1e-6)
        local = np.where(total > 0.02, wide, local)
    return cv2.resize(local, (w, h), interpolation=cv2.INTER_LINEAR).reshape(h, w)


def leftover_patches(lightness: np.ndarray, hole: np.ndarray, skin: np.ndarray, allowed: np.ndarray, face: float,
                     reach: float = 0.02, ring: float = 0.06, k: float = 3.0, floor: float = 8.0,
                     light_only: np.ndarray | None = None, k_light: float = 2.0) -> np.ndarray:
    """(h, w) bool: the pixels within ``reach`` of the face size of ``hole`` and ``allowed`` whose
    ``lightness`` (CIELAB L, 0-100) departs from the skin's local lightness (:func:`local_lightness`
    of the ``skin`` pixels from ``reach`` to ``ring`` beyond the hole, sigma ``ring``) by more
    than ``k`` robust standard deviations of the ring's own departures, and at least ``floor``,
    in pieces connected to the hole. Nothing where the ring has fewer than 50 skin pixels.

    ``light_only`` (the brows): pixels there are taken only when lighter than the skin, by
    ``k_light`` robust standard deviations (at least ``floor``): a brow's hairs are darker than the
    skin, so a light band in the brows' mask is no brow but a clear frame's top edge under it."""
    near = _within(hole, int(round(reach * face)))
    source = skin & _within(hole, int(round(ring * face))) & ~near
    out = np.zeros(hole.shape, bool)
    if source.sum() < 50:
        return out
    ys, xs = np.nonzero(near | source)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    crop = np.ascontiguousarray(lightness[y0:y1, x0:x1], np.float32)
    src = source[y0:y1, x0:x1]
    local = local_lightness(crop, src, ring * face)
    residual = crop - local
    r = residual[src]
    spread = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    limit = max(k * spread, floor)
    odd = (np.abs(residual) > limit) & allowed[y0:y1, x0:x1]
    if light_only is not None:
        odd |= (residual > max(k_light * spread, floor)) & light_only[y0:y1, x0:x1]
    odd &= near[y0:y1, x0:x1] & ~hole[y0:y1, x0:x1]
    count, labels = cv2.connectedComponents((odd | hole[y0:y1, x0:x1]).astype(np.uint8))
    touching = np.unique(labels[hole[y0:y1, x0:x1]])
    out[y0:y1, x0:x1] = odd & np.isin(labels, touching[touching > 0])
    return out
