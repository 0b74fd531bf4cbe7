"""Region masks from landmarks: face oval, eyes, mouth, lips and brows.

The detail stage works on the face minus the eyes and the mouth interior (section 2.4.1 keeps
wrinkle detection off eyes, mouth and brows); the hair stage skips the eyes' interior and the
mouth (the thesis used hue for that; landmarks are more reliable).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from scipy import ndimage as ndi

from lifelike.face.landmarks import LEFT_BROW, NOSE_TIP, RIGHT_BROW
from lifelike.types import FaceMasks, Landmarks

__all__ = ["face_masks", "grow_mask", "skin_beyond_oval", "contour_loops", "FACE_OVAL", "LEFT_EYE", "RIGHT_EYE", "OUTER_LIPS", "INNER_LIPS"]

_SHIFT = 4  # sub-pixel bits for cv2.fillPoly


def contour_loops(edges) -> list[np.ndarray]:
    """Order an undirected edge set made of closed loops into vertex loops.

    Parameters
    ----------
    edges : iterable of (int, int)

    Returns
    -------
    list of (k,) int64 arrays, one per loop, sorted by length (longest first).
    """
    neighbours: dict[int, list[int]] = {}
    for a, b in edges:
        neighbours.setdefault(a, []).append(b)
        neighbours.setdefault(b, []).append(a)
    if any(len(n) != 2 for n in neighbours.values()):
        raise ValueError("edges do not form disjoint closed loops")
    loops, seen = [], set()
    for start in sorted(neighbours):
        if start in seen:
            continue
        loop, previous, current = [start], None, start
        seen.add(start)
        while True:
            a, b = neighbours[current]
            nxt = a if a != previous else b
            if nxt == start:
                break
            loop.append(nxt)
            seen.add(nxt)
            previous, current = current, nxt
        loops.append(np.array(loop, dtype=np.int64))
    return sorted(loops, key=len, reverse=True)


@lru_cache(maxsize=1)
def _mediapipe_loops() -> dict[str, np.ndarray]:
    from lifelike.face.landmarks import _quiet_mediapipe

    face_mesh = _quiet_mediapipe().solutions.face_mesh
    outer, inner = contour_loops(face_mesh.FACEMESH_LIPS)
    return {
        "oval": contour_loops(face_mesh.FACEMESH_FACE_OVAL)[0],
        "left_eye": contour_loops(face_mesh.FACEMESH_LEFT_EYE)[0],
        "right_eye": contour_loops(face_mesh.FACEMESH_RIGHT_EYE)[0],
        "outer_lips": outer,
        "inner_lips": inner,
    }


def __getattr__(name: str):
    # FACE_OVAL etc. are read from the mediapipe wheel on first use, not at import.
    keys = {"FACE_OVAL": "oval", "LEFT_EYE": "left_eye", "RIGHT_EYE": "right_eye",
            "OUTER_LIPS": "outer_lips", "INNER_LIPS": "inner_lips"}
    if name in keys:
        return _mediapipe_loops()[keys[name]]
    raise AttributeError(name)


def _fill(polygons: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    scaled = [np.round(p[:, :2] * (1 << _SHIFT)).astype(np.int32) for p in polygons]
    cv2.fillPoly(mask, scaled, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return mask.astype(bool)


def face_masks(landmarks: Landmarks, shape: tuple[int, int], *, brow_margin: float = 0.012) -> FaceMasks:
    """Rasterise the landmark regions at the photo's full resolution.

    Parameters
    ----------
    landmarks : Landmarks
    shape : (int, int)
        ``(height, width)`` of the photo.
    brow_margin : float, optional
        The brow band is the brow polygon dilated by this fraction of the face size.

    Returns
    -------
    FaceMasks
    """
    loops = _mediapipe_loops()
    points = landmarks.points
    oval = _fill([points[loops["oval"]]], shape)
    eyes = _fill([points[loops["left_eye"]], points[loops["right_eye"]]], shape)
    mouth = _fill([points[loops["inner_lips"]]], shape)
    # A closed mouth's inner-lip polygon has almost no area, and a grid mesh would then bridge the
    # lips with a curtain that tears when the jaw opens: cut along the lip line (a few pixels wide).
    cut = np.zeros(shape, np.uint8)
    width = max(2, int(round(0.006 * landmarks.face_size)))
    lip_line = np.round(points[loops["inner_lips"], :2] * (1 << _SHIFT)).astype(np.int32)
    cv2.polylines(cut, [lip_line], True, 1, width, cv2.LINE_8, shift=_SHIFT)
    mouth |= cut.astype(bool)
    outer_lips = _fill([points[loops["outer_lips"]]], shape)
    brows = _fill([points[LEFT_BROW], points[RIGHT_BROW]], shape)
    radius = max(1, int(round(brow_margin * landmarks.face_size)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    brows = cv2.dilate(brows.astype(np.uint8), kernel).astype(bool)
    return FaceMasks(
        face=oval & ~eyes & ~mouth,
        eyes=eyes,
        mouth=mouth,
        brows=brows,
        lips=outer_lips & ~mouth,
    )


def grow_mask(mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` dilated by a disc: the pixels within ``radius`` px (Euclidean) of it.

    Exact distances (:func:`scipy.ndimage.distance_transform_edt` over the mask's box plus the
    radius), so the answer is the same bytes in every process: OpenCV's precise distance
    transform rounds in float32 with a result that follows its thread count, and the pixels at
    exactly ``radius`` fell on either side of it (a batch worker and the driver disagreed).

    Parameters
    ----------
    mask : (h, w) bool
    radius : float
        Pixels; <= 0 returns a copy of ``mask``.

    Returns
    -------
    (h, w) bool
    """
    mask = np.asarray(mask, bool)
    if radius <= 0 or not mask.any():
        return mask.copy()
    ys, xs = np.nonzero(mask)
    r = int(np.ceil(radius)) + 1
    h, w = mask.shape
    box = (slice(max(ys.min() - r, 0), min(ys.max() + r + 1, h)), slice(max(xs.min() - r, 0), min(xs.max() + r + 1, w)))
    out = np.zeros_like(mask)
    out[box] = ndi.distance_transform_edt(~mask[box]) <= radius
    return out


#: Bounds of the skin's spread in the rim (r, g chromaticity, log luminance): below, 8-bit noise on an
#: even face; above, the rim holds more than skin (glasses temples, strands over the face), and hair of
#: the skin's hue would pass (023's auburn hair with a rim spread of 0.034 in r).
_SPREAD_MIN, _SPREAD_MAX = (0.004, 0.004, 0.03), (0.015, 0.008, 0.16)


def skin_beyond_oval(pixels: np.ndarray, landmarks: Landmarks, masks: FaceMasks, *, reach: float = 0.45,
                     band: float = 0.08, sigmas: float = 3.0, open_mm: float = 2.0) -> np.ndarray:
    """Skin outside the landmark oval that belongs to the face: the forehead up to the hairline and
    the cheeks out to the ears (where :func:`lifelike.face.coarse.extended_mesh` carries the surface).

    The person's own skin is measured in the rim of the oval (the pixels within ``band`` x the face's
    width inside it, above the nose tip, off eyes, brows, mouth and lips): chromaticity
    ``(r, g) / (r + g + b)`` and log luminance, smoothed there (8 mm) into a local reference that is
    carried outward to each pixel from its nearest rim pixel. A pixel beyond the oval, within
    ``reach`` x the width of it and above the nose tip's level, is skin when it differs from its
    reference by at most ``sigmas`` robust spreads (1.4826 MAD of the rim's own differences, held
    between ``_SPREAD_MIN`` and ``_SPREAD_MAX``) in
    chromaticity and in luminance: hair is greyer, darker or lighter than the skin next to it, a
    background another hue. The skin pixels are opened by ``open_mm`` (stray strands), only the parts
    touching the oval are kept and holes are filled (the shadow of a deep furrow).

    Parameters
    ----------
    pixels : (h, w, 3) float
    landmarks : Landmarks
    masks : FaceMasks

    Returns
    -------
    (h, w) bool
        Never inside the landmark oval (nor its eyes and mouth).
    """
    face = masks.face
    cols = np.flatnonzero(face.any(axis=0))
    empty = np.zeros(face.shape, bool)
    if cols.size == 0:
        return empty
    width = float(cols[-1] - cols[0] + 1)
    mm = width / 140.0
    points = landmarks.points[:, :2]
    up = points[10] - points[152]
    up = up / max(float(np.linalg.norm(up)), 1e-9)
    rows_all, cols_all = np.indices(face.shape)
    above = ((cols_all - points[NOSE_TIP, 0]) * up[0] + (rows_all - points[NOSE_TIP, 1]) * up[1]) > 0
    near = grow_mask(face, reach * width) & ~ndi.binary_fill_holes(face) & above  # not the eyes or mouth
    blocked = grow_mask(masks.eyes | masks.brows | masks.mouth | masks.lips, 0.03 * width)
    rim = face & ~ndi.binary_erosion(face, iterations=max(1, int(band * width))) & above & ~blocked
    if rim.sum() < 50 or not near.any():
        return empty
    rows, cols = np.nonzero(near | face)
    box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    out = empty.copy()
    out[box] = _skin_in_box(np.asarray(pixels, np.float64)[box], face[box], rim[box], near[box], mm=mm,
                            sigmas=sigmas, open_mm=open_mm)
    return out


def _skin_in_box(rgb: np.ndarray, face: np.ndarray, rim: np.ndarray, near: np.ndarray, *, mm: float,
                 sigmas: float, open_mm: float) -> np.ndarray:
    """:func:`skin_beyond_oval` on the box around the face and its reach."""
    total = np.maximum(rgb.sum(axis=2), 1e-4)
    features = np.stack([rgb[..., 0] / total, rgb[..., 1] / total, np.log(total)], axis=-1)
    weight = _blur(rim.astype(np.float32), 8.0 * mm)
    reference = np.stack([_blur(np.where(rim, features[..., k], 0.0).astype(np.float32), 8.0 * mm)
                          for k in range(3)], axis=-1) / np.maximum(weight, 1e-6)[..., None]
    nearest = ndi.distance_transform_edt(~rim, return_distances=False, return_indices=True)
    difference = features - reference[nearest[0], nearest[1]]
    spread = np.clip(1.4826 * np.median(np.abs(difference[rim]), axis=0), _SPREAD_MIN, _SPREAD_MAX)
    z = difference / spread
    skin = near & (np.hypot(z[..., 0], z[..., 1]) <= sigmas) & (np.abs(z[..., 2]) <= sigmas)
    radius = max(1, int(round(open_mm * mm)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    skin = cv2.morphologyEx(skin.astype(np.uint8), cv2.MORPH_OPEN, kernel).astype(bool)
    # A smooth edge: the hairline is a band, not the outline of single strands.
    skin = _blur(skin.astype(np.float32), 2.0 * open_mm * mm) > 0.5
    labels, _ = ndi.label(skin | face)
    keep = np.unique(labels[face])
    skin = np.isin(labels, keep[keep > 0])
    return ndi.binary_fill_holes(skin) & ~face & near


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of a float32 image, run on an area-downsampled copy when ``sigma`` is wide."""
    f = max(1, int(sigma // 3))
    if f == 1:
        return cv2.GaussianBlur(image, (0, 0), sigma)
    h, w = image.shape
    small = cv2.resize(image, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
    return cv2.resize(cv2.GaussianBlur(small, (0, 0), sigma / f), (w, h), interpolation=cv2.INTER_LINEAR)
