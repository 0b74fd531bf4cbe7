"""Pictures people look at instead of reading numbers: landmarks over the photo, lighting fit.

Each function returns an ``(h, w, 3) uint8`` RGB image; :mod:`lifelike.outputs` saves them.
"""

from __future__ import annotations

import cv2
import numpy as np

from lifelike.render.sh import shading
from lifelike.types import Landmarks, Lighting, Mesh, PixelSurface

__all__ = ["landmarks_picture", "lighting_picture", "to_uint8", "label", "fit_side", "PICTURE_MAX_SIDE"]

_SHIFT = 4
#: Longest side of the pictures (not the maps): a 24 MP photo still gives pictures one can open.
PICTURE_MAX_SIDE = 2400


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Float [0, 1] image -> uint8 (rounded, clipped), through float32 (no float64 copy)."""
    out = np.multiply(image, np.float32(255.0), dtype=np.float32)
    out += np.float32(0.5)
    np.clip(out, 0, 255, out=out)
    return out.astype(np.uint8)


def fit_side(image: np.ndarray, max_side: int = PICTURE_MAX_SIDE) -> np.ndarray:
    """``image`` shrunk (area interpolation) so its longest side is at most ``max_side``."""
    longest = max(image.shape[:2])
    if longest <= max_side:
        return image
    factor = max_side / longest
    size = (max(1, round(image.shape[1] * factor)), max(1, round(image.shape[0] * factor)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def _face_box(points: np.ndarray, shape: tuple[int, int], margin: float = 0.25) -> tuple[slice, slice]:
    """Rows and columns of the landmarks' box grown by ``margin`` of its size on each side."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = margin * float(np.max(hi - lo))
    c0, r0 = np.maximum(np.floor(lo - pad).astype(int), 0)
    c1, r1 = np.minimum(np.ceil(hi + pad).astype(int) + 1, [shape[1], shape[0]])
    return slice(r0, r1), slice(c0, c1)


def label(image: np.ndarray, text: str) -> np.ndarray:
    """Write ``text`` in the top-left corner (white on a dark band), in place; returns it."""
    scale = max(0.5, image.shape[1] / 900.0)
    thickness = max(1, int(round(scale * 1.5)))
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    cv2.rectangle(image, (0, 0), (w + 12, h + base + 12), (20, 20, 20), -1)
    cv2.putText(image, text, (6, h + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thickness, cv2.LINE_AA)
    return image


def landmarks_picture(photo_pixels: np.ndarray, landmarks: Landmarks, coarse: Mesh, glasses=None) -> np.ndarray:
    """The photo with the coarse mesh's edges and the 478 landmarks drawn (iris in cyan), and the
    glasses (``glasses``, a :class:`lifelike.face.glasses.Glasses`) outlined in magenta and named
    in the label.

    Cropped to the face (the landmarks' box plus a quarter of its size each side) and at most
    :data:`PICTURE_MAX_SIDE` pixels, so a 24 MP photo gives a picture one can look at.
    """
    rows, cols = _face_box(landmarks.points[:, :2], photo_pixels.shape[:2])
    image = to_uint8(photo_pixels[rows, cols])
    size = max(image.shape[:2])
    thickness = max(1, size // 1500)
    origin = np.array([cols.start, rows.start], np.float64)
    points = np.round((landmarks.points[:, :2] - origin) * (1 << _SHIFT)).astype(np.int32)
    edges = np.unique(np.sort(np.concatenate([coarse.triangles[:, [0, 1]], coarse.triangles[:, [1, 2]],
                                              coarse.triangles[:, [2, 0]]]), axis=1), axis=0)
    overlay = image.copy()
    cv2.polylines(overlay, [points[e] for e in edges], False, (80, 255, 120), thickness, cv2.LINE_AA, shift=_SHIFT)
    image = cv2.addWeighted(overlay, 0.6, image, 0.4, 0)
    radius = max(1, size // 600) << _SHIFT
    for k, p in enumerate(points):
        colour = (0, 220, 255) if k >= 468 else (255, 60, 60)
        cv2.circle(image, (int(p[0]), int(p[1])), radius, colour, -1, cv2.LINE_AA, shift=_SHIFT)
    text = f"{len(points)} landmarks, {len(coarse.triangles)} triangles"
    if glasses is not None:
        # --- glasses (lifelike.face.glasses) ---
        if glasses.present:
            outline, _ = cv2.findContours(glasses.mask[rows, cols].astype(np.uint8), cv2.RETR_LIST,
                                          cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(image, outline, -1, (255, 0, 255), max(1, size // 500), cv2.LINE_AA)
        kind = ("tinted" if glasses.tinted else "clear") if glasses.present else "none"
        text += f"; glasses {kind} ({glasses.confidence:.2f})"
    return fit_side(label(image, text))


def lighting_picture(photo_pixels: np.ndarray, surface: PixelSurface, lighting: Lighting) -> np.ndarray:
    """Side by side: the photo | mean skin albedo x fitted SH shading | the shading | de-lit albedo.

    All four are cropped to the face's box and shrunk *before* shading so the strip is at most
    :data:`PICTURE_MAX_SIDE` wide: a 24 MP photo gives a picture one can look at, in a blink.
    """
    mask = surface.mask
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    pad = 10
    r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, mask.shape[0])
    c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, mask.shape[1])
    crop = (slice(r0, r1), slice(c0, c1))
    factor = min(1.0, PICTURE_MAX_SIDE / max(4 * (c1 - c0), r1 - r0))
    size = (max(1, round((c1 - c0) * factor)), max(1, round((r1 - r0) * factor)))

    def shrink(image, interpolation=cv2.INTER_AREA):
        return image if factor == 1.0 else cv2.resize(image, size, interpolation=interpolation)

    m = shrink(mask[crop].astype(np.uint8), cv2.INTER_NEAREST).astype(bool)
    normals = shrink(surface.normals[crop])
    normals = normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    photo, albedo = shrink(photo_pixels[crop]), shrink(lighting.albedo[crop])
    shade = shading(normals, lighting.coefficients)
    # The re-render uses the mean skin albedo: with the per-pixel albedo it would copy the photo.
    rendered = np.where(m[:, :, None], lighting.skin_albedo * shade, 0.0)
    grey = shade / max(float(shade[m].max()) if m.any() else 1.0, 1e-6)
    panels = [
        label(to_uint8(photo), "photo"),
        label(to_uint8(np.where(m[:, :, None], rendered, photo * 0.3)), "skin albedo x SH light"),
        label(to_uint8(np.where(m[:, :, None], grey, 0.0)), "SH shading"),
        label(to_uint8(np.where(m[:, :, None], albedo, 0.0)), "de-lit albedo"),
    ]
    return fit_side(np.concatenate(panels, axis=1))
