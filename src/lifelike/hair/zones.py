"""Where facial hair may grow, from landmarks: beard, moustache, eyebrow and eyelash zones.

The thesis analyses the whole image and skips the eyes' interior and the mouth by hue; landmarks
say more: the beard zone is the jaw contour pushed outward (a beard hangs below the jaw) below the
cheekbones, minus the nose; the moustache is its part between the nose and the upper lip; the
eyebrow zone is the brow band; the eyelash zone a thin ring around each eye. Eyes, mouth, lips and
glasses frames are never analysed. A frame is found as long, smooth edges in the band around the
eyes that no facial feature explains (section 3.8's "subject with eyeglasses").
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from skimage.measure import label, regionprops

from lifelike.face.landmarks import (IBUG68, LEFT_EYE_CENTER, LEFT_LOWER_EYELID, LEFT_UPPER_EYELID, NOSE_TIP,
                                     NOSE_TOP, RIGHT_EYE_CENTER, RIGHT_LOWER_EYELID, RIGHT_UPPER_EYELID)
from lifelike.types import FaceMasks, Landmarks

__all__ = ["REGIONS", "BEARD", "MOUSTACHE", "EYEBROW", "EYELASH", "UPPER_REGIONS", "HairZones", "hair_zones",
           "glasses_mask", "region_anchor", "face_axes"]

log = logging.getLogger(__name__)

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
    """

    label: np.ndarray
    glasses: np.ndarray
    has_glasses: bool

    @property
    def region(self) -> np.ndarray:
        """``(h, w) bool``: every analysed pixel."""
        return self.label >= 0


def _fill(poly: np.ndarray, shape) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(poly * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _grow(mask: np.ndarray, radius: float) -> np.ndarray:
    """``mask`` dilated by a disk of ``radius`` px, in time independent of the radius."""
    if not mask.any():
        return mask.copy()
    ys, xs = np.nonzero(mask)
    r = int(np.ceil(radius)) + 1
    h, w = mask.shape
    y0, y1, x0, x1 = max(ys.min() - r, 0), min(ys.max() + r + 1, h), max(xs.min() - r, 0), min(xs.max() + r + 1, w)
    out = np.zeros_like(mask)
    dist = cv2.distanceTransform((~mask[y0:y1, x0:x1]).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    out[y0:y1, x0:x1] = dist <= radius
    return out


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


def glasses_mask(pixels: np.ndarray, landmarks: Landmarks, masks: FaceMasks, *,
                 min_length: float = 0.9, min_support: float = 1.2) -> tuple[np.ndarray, bool]:
    """Find glasses frames: long smooth edges around the eyes that no facial feature explains.

    In a band around each eye (from the brows to a little more than an eye width below the eye)
    Canny edges of the value channel are split into connected curves; curves longer than
    ``min_length`` eye widths that are not on the eyebrow band nor the eyelids count. Glasses are
    present when such curves run below both eyes (the lower rims: nothing else there is long and
    smooth) and their length sums to ``min_support`` eye widths per eye.

    Returns
    -------
    mask : (h, w) bool
        The frame curves dilated by a frame's width (empty without glasses).
    present : bool
    """
    pts = landmarks.points[:, :2]
    h, w = masks.face.shape
    out = np.zeros((h, w), bool)
    widths, found = [], []
    face = landmarks.face_size
    for upper, lower, centre in ((RIGHT_UPPER_EYELID, RIGHT_LOWER_EYELID, RIGHT_EYE_CENTER),
                                 (LEFT_UPPER_EYELID, LEFT_LOWER_EYELID, LEFT_EYE_CENTER)):
        eye_w = float(np.linalg.norm(pts[upper[0]] - pts[upper[-1]]))
        c = pts[centre]
        x0, x1 = int(max(0, c[0] - 1.3 * eye_w)), int(min(w, c[0] + 1.3 * eye_w))
        y0, y1 = int(max(0, c[1] - 1.0 * eye_w)), int(min(h, c[1] + 1.2 * eye_w))
        if x1 - x0 < 8 or y1 - y0 < 8:
            found.append(False)
            continue
        v = cv2.cvtColor(np.ascontiguousarray(pixels[y0:y1, x0:x1], np.float32), cv2.COLOR_RGB2HSV)[..., 2]
        crop = np.clip(v * 255, 0, 255).astype(np.uint8)
        crop = cv2.GaussianBlur(crop, (0, 0), max(1.0, eye_w / 40))
        edges = cv2.Canny(crop, 30, 80) > 0
        lids = np.zeros(crop.shape, np.uint8)
        for contour in (upper, lower):
            cv2.polylines(lids, [np.round(pts[contour] - [x0, y0]).astype(np.int32)], False, 1,
                          thickness=max(1, int(eye_w * 0.12)))
        explained = masks.eyes[y0:y1, x0:x1] | (lids > 0) | masks.brows[y0:y1, x0:x1]
        edges &= ~explained
        lab = label(edges, connectivity=2)
        below = 0.0
        keep = np.zeros_like(edges)
        for prop in regionprops(lab):
            rr0, cc0, rr1, cc1 = prop.bbox
            extent = max(rr1 - rr0, cc1 - cc0)
            if extent < min_length * eye_w * 0.5 or prop.area < min_length * eye_w * 0.5:
                continue
            keep |= lab == prop.label
            cy = prop.centroid[0] + y0
            if cy > c[1] + 0.25 * eye_w:
                below += prop.area
        found.append(below >= 0.5 * eye_w and keep.sum() >= min_support * eye_w)
        out[y0:y1, x0:x1] |= keep
        widths.append(eye_w)
    present = len(found) == 2 and all(found)
    if not present:
        return np.zeros((h, w), bool), False
    ys, xs = np.nonzero(out)
    pad = int(0.02 * face) + 2
    by0, bx0 = max(ys.min() - pad, 0), max(xs.min() - pad, 0)
    by1, bx1 = min(ys.max() + pad + 1, h), min(xs.max() + pad + 1, w)
    out[by0:by1, bx0:bx1] = _grow(out[by0:by1, bx0:bx1], 0.012 * face)
    log.info("glasses frames detected (%d px masked)", int(out.sum()))
    return out, True


def hair_zones(landmarks: Landmarks, masks: FaceMasks, *, pixels: np.ndarray | None = None,
               beard_spread: float = 1.18, lash_ring: float = 0.02, detect_glasses: bool = True) -> HairZones:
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

    Returns
    -------
    HairZones
    """
    shape = masks.face.shape
    pts = landmarks.points[:, :2]
    face = landmarks.face_size
    eyes_mid, down = face_axes(pts)
    nose_tip = pts[NOSE_TIP]
    jaw = pts[IBUG68[:17]]
    spread = nose_tip + beard_spread * (jaw - nose_tip)
    # Close the polygon across the cheeks at 60% of the way from the eyes to the nose tip.
    cut = eyes_mid + 0.6 * np.dot(nose_tip - eyes_mid, down) * down
    side = np.array([-down[1], down[0]])
    reach = 1.2 * np.max(np.abs((jaw - eyes_mid) @ side))
    top = np.array([cut + reach * side, cut - reach * side])
    if np.dot(top[0] - top[1], spread[0] - spread[-1]) < 0:
        top = top[::-1]
    beard_poly = np.vstack([spread, top[::-1]])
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
    beard &= ((xx - cut[0]) * down[0] + (yy - cut[1]) * down[1]) > 0
    nose = cv2.convexHull(np.round(pts[IBUG68[27:36]] * 16).astype(np.int32))
    nose_mask = np.zeros(local, np.uint8)
    cv2.fillConvexPoly(nose_mask, nose, 1, shift=4)
    nose_mask = _grow(nose_mask.astype(bool), 0.012 * face)
    beard &= ~nose_mask
    # Moustache: between the nose bottom and the upper lip, a little wider than the mouth.
    mouth_l, mouth_r = pts[IBUG68[48]], pts[IBUG68[54]]
    centre = 0.5 * (mouth_l + mouth_r)
    half = 0.5 * np.linalg.norm(mouth_r - mouth_l) * 1.25
    top_y = np.dot(pts[IBUG68[33]] - eyes_mid, down) - 0.01 * face
    bottom_y = np.dot(pts[IBUG68[51]] - eyes_mid, down) + 0.01 * face
    corners = [centre + half * side, centre - half * side]
    across = [np.dot(p - eyes_mid, side) * side for p in corners]
    quad = np.array([eyes_mid + top_y * down + across[0], eyes_mid + top_y * down + across[1],
                     eyes_mid + bottom_y * down + across[1], eyes_mid + bottom_y * down + across[0]])
    moustache = _fill(quad, local) & beard
    eyes = masks.eyes[box]
    lash = _grow(eyes, lash_ring * face) & ~eyes
    glasses, has_glasses = (glasses_mask(pixels, landmarks, masks) if (detect_glasses and pixels is not None)
                            else (np.zeros(shape, bool), False))
    lab = np.full(local, -1, np.int8)
    lab[beard] = BEARD
    lab[moustache] = MOUSTACHE
    lab[lash] = EYELASH
    lab[masks.brows[box] & ~eyes] = EYEBROW
    lab[eyes | masks.mouth[box] | masks.lips[box] | glasses[box]] = -1
    full = np.full(shape, -1, np.int8)
    full[box] = lab
    return HairZones(label=full, glasses=glasses, has_glasses=has_glasses)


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
