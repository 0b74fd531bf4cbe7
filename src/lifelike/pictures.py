"""Pictures people look at instead of reading numbers: landmarks over the photo, lighting fit.

Each function returns an ``(h, w, 3) uint8`` RGB image; :mod:`lifelike.outputs` saves them.
"""

from __future__ import annotations

import cv2
import numpy as np

from lifelike.render.sh import shading
from lifelike.types import Landmarks, Lighting, Mesh, PixelSurface

__all__ = ["landmarks_picture", "lighting_picture", "to_uint8", "label"]

_SHIFT = 4


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Float [0, 1] image -> uint8 (rounded, clipped)."""
    return np.clip(np.asarray(image, np.float64) * 255.0 + 0.5, 0, 255).astype(np.uint8)


def label(image: np.ndarray, text: str) -> np.ndarray:
    """Write ``text`` in the top-left corner (white on a dark band), in place; returns it."""
    scale = max(0.5, image.shape[1] / 900.0)
    thickness = max(1, int(round(scale * 1.5)))
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    cv2.rectangle(image, (0, 0), (w + 12, h + base + 12), (20, 20, 20), -1)
    cv2.putText(image, text, (6, h + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thickness, cv2.LINE_AA)
    return image


def landmarks_picture(photo_pixels: np.ndarray, landmarks: Landmarks, coarse: Mesh) -> np.ndarray:
    """The photo with the coarse mesh's edges and the 478 landmarks drawn (iris in cyan)."""
    image = to_uint8(photo_pixels).copy()
    size = max(image.shape[:2])
    thickness = max(1, size // 1500)
    points = np.round(landmarks.points[:, :2] * (1 << _SHIFT)).astype(np.int32)
    edges = np.unique(np.sort(np.concatenate([coarse.triangles[:, [0, 1]], coarse.triangles[:, [1, 2]],
                                              coarse.triangles[:, [2, 0]]]), axis=1), axis=0)
    overlay = image.copy()
    cv2.polylines(overlay, [points[e] for e in edges], False, (80, 255, 120), thickness, cv2.LINE_AA, shift=_SHIFT)
    image = cv2.addWeighted(overlay, 0.6, image, 0.4, 0)
    radius = max(1, size // 600) << _SHIFT
    for k, p in enumerate(points):
        colour = (0, 220, 255) if k >= 468 else (255, 60, 60)
        cv2.circle(image, (int(p[0]), int(p[1])), radius, colour, -1, cv2.LINE_AA, shift=_SHIFT)
    return label(image, f"{len(points)} landmarks, {len(coarse.triangles)} triangles")


def lighting_picture(photo_pixels: np.ndarray, surface: PixelSurface, lighting: Lighting) -> np.ndarray:
    """Side by side: the photo | mean skin albedo x fitted SH shading | the shading | de-lit albedo.

    All four are cropped to the face's box, so a 24 MP photo gives a picture one can look at.
    """
    mask = surface.mask
    rows, cols = np.nonzero(mask)
    pad = 10
    r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, mask.shape[0])
    c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, mask.shape[1])
    crop = (slice(r0, r1), slice(c0, c1))
    m = mask[crop]
    shade = shading(surface.normals[crop], lighting.coefficients)
    # The re-render uses the mean skin albedo: with the per-pixel albedo it would copy the photo.
    rendered = np.where(m[:, :, None], lighting.skin_albedo * shade, 0.0)
    grey = shade / max(float(shade[m].max()), 1e-6)
    panels = [
        label(to_uint8(photo_pixels[crop]).copy(), "photo"),
        label(to_uint8(np.where(m[:, :, None], rendered, photo_pixels[crop] * 0.3)).copy(), "skin albedo x SH light"),
        label(to_uint8(np.where(m[:, :, None], grey, 0.0)).copy(), "SH shading"),
        label(to_uint8(np.where(m[:, :, None], lighting.albedo[crop], 0.0)).copy(), "de-lit albedo"),
    ]
    picture = np.concatenate(panels, axis=1)
    longest = max(picture.shape[:2])
    if longest > 2400:  # keep report pictures small
        factor = 2400 / longest
        picture = cv2.resize(picture, (int(picture.shape[1] * factor), int(picture.shape[0] * factor)),
                             interpolation=cv2.INTER_AREA)
    return picture
