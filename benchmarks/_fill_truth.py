"""The glasses fill judged against the truth: glasses masks carried onto faces without glasses.

A photo with glasses has no truth under its frames; a photo without glasses has: the skin that a
glasses mask of the same shape would hide. :func:`fill_truth` fills such a carried mask the way
:func:`lifelike.head.texture.clean_texture` fills glasses and compares the result with the photo
(used by ``head_wrap.py`` on the photos of its run that have no glasses).
"""

from __future__ import annotations

import numpy as np

#: Landmarks (MediaPipe) that carry a glasses mask from one face to another: eye corners, the nose's
#: bridge and tip, brows, forehead top, cheek sides.
_CARRY = [33, 133, 263, 362, 168, 1, 105, 334, 70, 300, 10, 234, 454]


def fill_truth(character, masks_from: dict) -> list[dict]:
    """The glasses fill against the skin it replaces: each glasses photo's filled mask (``masks_from``:
    name -> (mask, landmarks)) carried onto ``character`` (a face without glasses) by the affine
    of the :data:`_CARRY` landmarks, the eyes' guard left out, filled as :func:`clean_texture`
    fills glasses, and compared with the photo: the lightness (CIELAB L) of both smoothed over the
    judged pixels (skin by both :class:`SkinModel` tests, inside the face oval, eyes, brows and the
    hair stage's strands out; Gaussian sigma 1.5 % of the face size) and differenced: ``mae`` the
    mean absolute error, ``above`` / ``below`` the median signed error above / below the eyes' line."""
    import cv2
    from scipy.ndimage import binary_fill_holes

    from lifelike.face.regions import grow_mask as _within
    from lifelike.head import texture as T
    from lifelike.head.fill import surface_shading
    from lifelike.head.leftovers import eye_guard

    photo, masks, lm = character.photo.pixels, character.masks, character.landmarks
    h, w = photo.shape[:2]
    face = lm.face_size
    hair = character.hair.hair_mask((h, w)) if getattr(character, "hair", None) is not None else None
    features = _within(masks.eyes | masks.brows | masks.lips | masks.mouth, int(round(0.03 * face)))
    model = T.SkinModel.fit(photo, masks.face & ~features & ~(hair if hair is not None else False))
    lit = T.SkinModel.fit(photo, masks.face & ~_within(masks.eyes | masks.brows | masks.lips, int(round(0.01 * face))),
                          lightness_weight=1.0)
    shade = surface_shading(character.coarse_surface or character.surface, character.lighting.coefficients)
    lightness = cv2.cvtColor(np.clip(photo, 0, 1).astype(np.float32), cv2.COLOR_RGB2LAB)[..., 0]
    guard, eye_line = eye_guard(masks, lm), float(lm.points[[33, 133, 263, 362], 1].mean())
    rows = []
    for name, (mask, points) in masks_from.items():
        affine, _ = cv2.estimateAffine2D(points[_CARRY, :2].astype(np.float32), lm.points[_CARRY, :2].astype(np.float32))
        hole = (cv2.warpAffine(mask.astype(np.uint8), affine, (w, h), flags=cv2.INTER_NEAREST) > 0) & ~guard
        foreign = T._beyond_face(photo, _within(hole, int(round(0.1 * face))), masks, model, 4.0)
        filled, _ = T._fill_glasses(photo, character.lighting.albedo, hole, model, masks, face, 4.0, foreign, hair, shade)
        judged = hole & binary_fill_holes(masks.face) & ~_within(masks.eyes | masks.brows, int(round(0.01 * face)))
        if hair is not None:
            judged &= ~hair
        ys, xs = np.nonzero(judged)
        ok = (model.distance(photo[ys, xs]) <= 4) & (lit.distance(photo[ys, xs]) <= 4)
        on = np.zeros((h, w), bool)
        on[ys[ok], xs[ok]] = True
        sigma = 0.015 * face
        weight = np.maximum(cv2.GaussianBlur(on.astype(np.float32), (0, 0), sigma), 1e-6)
        low = lambda img: cv2.GaussianBlur(np.where(on, img, 0).astype(np.float32), (0, 0), sigma) / weight  # noqa: E731
        filled_l = cv2.cvtColor(np.clip(filled, 0, 1).astype(np.float32), cv2.COLOR_RGB2LAB)[..., 0]
        error = (low(filled_l) - low(lightness))[on]
        up = np.nonzero(on)[0] < eye_line
        rows.append({"mask of": name, "px": int(on.sum()), "mae": float(np.abs(error).mean()) if on.any() else 0.0,
                     "above": float(np.median(error[up])) if up.any() else 0.0,
                     "below": float(np.median(error[~up])) if (~up).any() else 0.0})
    return rows
