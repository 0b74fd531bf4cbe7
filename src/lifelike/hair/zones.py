"""Where facial hair may grow, from landmarks: beard, moustache, eyebrow and eyelash zones.

The thesis analyses the whole image and skips the eyes' interior and the mouth by hue; landmarks
say more: the beard zone is the jaw contour pushed outward (a beard hangs below the jaw) below the
cheekbones, minus the nose; the moustache is its part between the nose and the upper lip; the
eyebrow zone is the brow band; the eyelash zone a thin ring around each eye. Eyes, mouth, lips and
glasses frames are never analysed (the frame from :func:`lifelike.face.glasses.detect_glasses`,
section 3.8's "subject with eyeglasses").
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lifelike.face.glasses import Glasses, detect_glasses as find_glasses
from lifelike.face.landmarks import IBUG68, LEFT_EYE_CENTER, NOSE_TIP, NOSE_TOP, RIGHT_EYE_CENTER
from lifelike.face.regions import grow_mask as _grow
from lifelike.types import FaceMasks, Landmarks

__all__ = ["REGIONS", "BEARD", "MOUSTACHE", "EYEBROW", "EYELASH", "UPPER_REGIONS", "HairZones", "hair_zones",
           "region_anchor", "face_axes"]

#: Region names, indexed by ``Strands.region``.
REGIONS = ("beard", "moustache", "eyebrow", "eyelash")
BEARD, MOUSTACHE, EYEBROW, EYELASH = range(4)
#: Regions counted as the upper face in Tables 3.2/3.3 (the rest are "lower").
UPPER_REGIONS = (EYEBROW, EYELASH)


@dataclass(frozen=True)
class HairZones:
    """Per-pixel hair zones of one face.

    Attributes
    ----------
    label : (h, w) int8
        Region index (see :data:`REGIONS`) or -1 where no hair is analysed.
    glasses : (h, w) bool
        Detected glasses frames (excluded).
    has_glasses : bool
    found_glasses : Glasses or None
        The detector's whole answer (:func:`lifelike.face.glasses.detect_glasses`; None when not run).
    """

    label: np.ndarray
    glasses: np.ndarray
    has_glasses: bool
    found_glasses: Glasses | None = None

    @property
    def region(self) -> np.ndarray:
        """``(h, w) bool``: every analysed pixel."""
        return self.label >= 0


def _fill(poly: np.ndarray, shape) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(poly * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _disk(radius: float) -> np.ndarray:
    r = max(1, int(round(radius)))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def face_axes(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint of the iris centres ``(2,)`` and the face's unit "down" direction ``(2,)`` (toward the mouth)."""
    eyes_mid = 0.5 * (pts[LEFT_EYE_CENTER] + pts[RIGHT_EYE_CENTER])
    mouth = 0.5 * (pts[IBUG68[51]] + pts[IBUG68[57]])
    down = mouth - eyes_mid
    down /= max(np.linalg.norm(down), 1e-9)
    return eyes_mid, down


def hair_zones(landmarks: Landmarks, masks: FaceMasks, *, pixels: np.ndarray | None = None,
               beard_spread: float = 1.18, lash_ring: float = 0.02, detect_glasses: bool = True,
               glasses: Glasses | None = None) -> HairZones:
    """Label the pixels where each kind of facial hair is analysed.

    Parameters
    ----------
    landmarks : Landmarks
    masks : FaceMasks
    pixels : (h, w, 3) float, optional
        The photo, for glasses detection.
    beard_spread : float
        The jaw contour is scaled by this factor about the nose tip (beards hang below the jaw).
    lash_ring : float
        Width of the eyelash ring around each eye, fraction of the face size.
    detect_glasses : bool
    glasses : Glasses, optional
        Glasses found earlier on this face (else detected here when ``detect_glasses``).

    Returns
    -------
    HairZones
    """
    shape = masks.face.shape
    pts = landmarks.points[:, :2]
    face = landmarks.face_size
    eyes_mid, down = face_axes(pts)
    jaw = pts[IBUG68[:17]]
    side = np.array([-down[1], down[0]])
    beard_poly, cut = _beard_polygon(pts, eyes_mid, down, side, beard_spread)
    # Everything happens in the face's box (24 MP photos: full-size dilations would dominate).
    allp = np.vstack([beard_poly, pts])
    margin = 0.05 * face
    x0, y0 = np.maximum(np.floor(allp.min(axis=0) - margin).astype(int), 0)
    x1 = int(min(np.ceil(allp[:, 0].max() + margin) + 1, shape[1]))
    y1 = int(min(np.ceil(allp[:, 1].max() + margin) + 1, shape[0]))
    box = (slice(y0, y1), slice(x0, x1))
    local = (y1 - y0, x1 - x0)
    off = np.array([x0, y0], float)
    pts = pts - off
    beard_poly, cut, eyes_mid = beard_poly - off, cut - off, eyes_mid - off
    beard = _fill(beard_poly, local)
    # Keep the side of the cheek line toward the chin.
    yy, xx = np.mgrid[0:local[0], 0:local[1]]
    along = (xx - eyes_mid[0]) * down[0] + (yy - eyes_mid[1]) * down[1]
    beard &= along > np.dot(cut - eyes_mid, down)
    # A beard hangs below the jaw, not beside the cheeks: beyond the jaw line only below the
    # mouth's corners (above them, outside the face is scalp hair or background).
    inside = _grow(_fill(jaw - off, local), 0.01 * face)
    mouth_level = np.dot(0.5 * (pts[IBUG68[48]] + pts[IBUG68[54]]) - eyes_mid, down)
    beard &= inside | (along > mouth_level)
    nose = cv2.convexHull(np.round(pts[IBUG68[27:36]] * 16).astype(np.int32))
    nose_mask = np.zeros(local, np.uint8)
    cv2.fillConvexPoly(nose_mask, nose, 1, shift=4)
    nose_mask = _grow(nose_mask.astype(bool), 0.012 * face)
    beard &= ~nose_mask
    moustache = _fill(_moustache_quad(pts, eyes_mid, down, side, face), local) & beard
    eyes = masks.eyes[box]
    lash = _grow(eyes, lash_ring * face) & ~eyes
    if glasses is None and detect_glasses and pixels is not None:
        glasses = find_glasses(pixels, landmarks)
    frame = glasses.mask if glasses is not None else np.zeros(shape, bool)
    lab = np.full(local, -1, np.int8)
    lab[beard] = BEARD
    lab[moustache] = MOUSTACHE
    lab[lash] = EYELASH
    lab[masks.brows[box] & ~eyes] = EYEBROW
    lab[eyes | masks.mouth[box] | masks.lips[box] | frame[box]] = -1
    full = np.full(shape, -1, np.int8)
    full[box] = lab
    return HairZones(label=full, glasses=frame, has_glasses=bool(glasses is not None and glasses.present),
                     found_glasses=glasses)


def _beard_polygon(pts: np.ndarray, eyes_mid: np.ndarray, down: np.ndarray, side: np.ndarray,
                   beard_spread: float) -> tuple[np.ndarray, np.ndarray]:
    """The beard zone's outline ``(n, 2)`` (the jaw spread about the nose tip, closed across the
    cheeks) and the point ``(2,)`` of the cheek line it is closed along."""
    nose_tip = pts[NOSE_TIP]
    jaw = pts[IBUG68[:17]]
    spread = nose_tip + beard_spread * (jaw - nose_tip)
    # Close the polygon across the cheeks at 60% of the way from the eyes to the nose tip.
    cut = eyes_mid + 0.6 * np.dot(nose_tip - eyes_mid, down) * down
    reach = 1.2 * np.max(np.abs((jaw - eyes_mid) @ side))
    top = np.array([cut + reach * side, cut - reach * side])
    if np.dot(top[0] - top[1], spread[0] - spread[-1]) < 0:
        top = top[::-1]
    return np.vstack([spread, top[::-1]]), cut


def _moustache_quad(pts: np.ndarray, eyes_mid: np.ndarray, down: np.ndarray, side: np.ndarray,
                    face: float) -> np.ndarray:
    """``(4, 2)``: between the nose bottom and the upper lip, a little wider than the mouth."""
    mouth_l, mouth_r = pts[IBUG68[48]], pts[IBUG68[54]]
    centre = 0.5 * (mouth_l + mouth_r)
    half = 0.5 * np.linalg.norm(mouth_r - mouth_l) * 1.25
    top_y = np.dot(pts[IBUG68[33]] - eyes_mid, down) - 0.01 * face
    bottom_y = np.dot(pts[IBUG68[51]] - eyes_mid, down) + 0.01 * face
    corners = [centre + half * side, centre - half * side]
    across = [np.dot(p - eyes_mid, side) * side for p in corners]
    return np.array([eyes_mid + top_y * down + across[0], eyes_mid + top_y * down + across[1],
                     eyes_mid + bottom_y * down + across[1], eyes_mid + bottom_y * down + across[0]])


def region_anchor(landmarks: Landmarks, region: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The Eq. (3.6) landmark of each hair: nose tip (beard, moustache), nose top (eyebrows),
    the nearer iris centre (eyelashes).

    Parameters
    ----------
    region : (T,) int
    xy : (T, 2) float
        A point of each hair (to pick the nearer eye).

    Returns
    -------
    (T, 2) float
    """
    pts = landmarks.points[:, :2]
    region = np.asarray(region)
    out = np.repeat(pts[NOSE_TIP][None], region.size, axis=0)
    out[region == EYEBROW] = pts[NOSE_TOP]
    lash = region == EYELASH
    if lash.any():
        el, er = pts[LEFT_EYE_CENTER], pts[RIGHT_EYE_CENTER]
        d_l = np.linalg.norm(xy[lash] - el, axis=1)
        d_r = np.linalg.norm(xy[lash] - er, axis=1)
        out[lash] = np.where((d_l < d_r)[:, None], el, er)
    return out
