"""The brows under a glasses mask: kept, or refilled with brow, never painted with skin.

The glasses' mask (the detector's frames, grown) often reaches into the brows: a frame's top rim
runs along them, and the mask's growth and the frame searches take their lower half. The skin's fill
(:mod:`lifelike.head.fill`) would paint skin there and the head would lose the brows the rig moves
(section 3.2). :func:`keep_brows` sorts the mask's pixels inside the brows' mask: those of the
brow's colour (within 3 of a robust Gaussian of the brows' mask's pixels, hairs and the skin
between, with the full lightness, :class:`lifelike.head.texture.SkinModel`: a rim is mostly a
minority of them) are the brow and are kept as the photo shows them; the others (a rim's colour,
a clear rim's light edge) are refilled from the brow's pixels that are left (:func:`lifelike.head.fill.fill_skin` with the brow as the
source: the brow's colour and its hairs' grain). A brow with too little of its colour left to copy
is left to the skin's fill, and so are the brows under tinted lenses (the caller's choice). A rim as
dark as the brow and as wide as a good part of it passes as brow and is kept.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import label

from lifelike.head.fill import fill_skin_box

__all__ = ["keep_brows"]


def keep_brows(photo: np.ndarray, albedo: np.ndarray, hole: np.ndarray, brows: np.ndarray, model, face: float,
               threshold: float = 3.0, seen: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Photo and albedo with the pixels of ``hole`` inside ``brows`` not of the brow's colour refilled
    from the brow, and the (h, w) bool pixels of ``hole`` the skin's fill must leave alone (kept or refilled).

    Parameters
    ----------
    photo, albedo : (h, w, 3) float
    hole : (h, w) bool
        The glasses' mask, grown.
    brows : (h, w) bool
        The brows' mask (both brows).
    model : lifelike.head.texture.SkinModel
        Its class fits the brow's colour (``type(model).fit``).
    face : float
        The face size (px).
    threshold : float
        Mahalanobis distance to the brow's colour beyond which a pixel is not brow.
    seen : float
        The least share of a brow's pixels not refilled for it to be refilled from itself.
    """
    inside = brows & hole
    none = np.zeros(hole.shape, bool)
    brow_model = type(model).fit(photo, brows, lightness_weight=1.0) if inside.any() else None
    if brow_model is None:
        return photo, albedo, none
    ys, xs = np.nonzero(inside)
    frame = none.copy()
    far = brow_model.distance(photo[ys, xs]) > threshold
    frame[ys[far], xs[far]] = True
    parts, count = label(brows)
    left = none.copy()  # the brows too hidden to copy: the skin's fill takes their mask pixels
    for k in range(1, count + 1):
        brow = parts == k
        if (brow & ~frame).sum() < seen * brow.sum():
            left |= brow
    frame &= ~left
    if frame.any():
        # the hairs are finer than the skin's pores and wrinkles: their grain at 0.5 % of the face size
        photo, albedo = fill_skin_box([photo, albedo], frame, brows & ~frame & ~left, int(round(0.03 * face)),
                                      grain_sigma=max(0.005 * face, 1.0), band=max(0.015 * face, 3.0),
                                      ramp=max(0.004 * face, 1.5))
    return photo, albedo, inside & ~left
