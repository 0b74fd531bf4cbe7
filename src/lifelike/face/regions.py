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

from lifelike.face.landmarks import LEFT_BROW, RIGHT_BROW
from lifelike.types import FaceMasks, Landmarks

__all__ = ["face_masks", "grow_mask", "contour_loops", "FACE_OVAL", "LEFT_EYE", "RIGHT_EYE", "OUTER_LIPS", "INNER_LIPS"]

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
