"""Glasses on a face: present or not, tinted or clear, and where the frame lies.

One detector for every stage (the hair zones skip the frame, the detail stage keeps wrinkles off
it, ``result.json`` and ``landmarks.png`` report it). It looks where the landmarks say a frame must
be (thesis section 3.8's "subject with eyeglasses"), in a face-aligned frame so that the pose and
the photo's resolution do not matter:

* the *bridge*: every frame, rimmed or rimless, clear or tinted, crosses the nose between the eyes
  as one horizontal bar; on the columns around the nose's top the median over the columns of the
  bar profile (a row against the rows 3 px above and below) is the decision cue: the nose's own
  skin is smooth across its width, so a row that stands out over the whole width is the bridge;
* the *rims*: around each eye, beyond the lids and the eye bag, a lens's rim is one continuous
  curve of strong luminance step; dynamic programming finds the most continuous such curve over
  three quarters of the way round (the top, where the brows are, is not used); the rims give the
  frame's mask and a floor on the evidence (a face with no curve at all around its eyes wears no
  glasses);
* the *tint*: a tinted lens darkens the skin it covers: the ratio of the luminance just below
  the eye (under a lens) to the cheek's below the rim;
* the *skin below the lenses*: the same cheek boxes, where no frame can be, must show the face's
  own skin. When the landmarks were placed on an object held in front of the face (a camera at
  the eye), the "cheek" is that object, whose colour is no skin's (a hue outside skin's red to
  yellow range): the evidence is scaled down by how much of the worse cheek is not skin, since
  what looks like a frame there is the object's edges.

Measured on the labelled portraits with a face found: bridge on bare skin 0.00-0.045 except a
finger's knuckle crease over the nose of a face behind a camera (0.100), frames 0.079-0.27 (thin
metal, rimless-looking light frames and three-quarter faces included); threshold 0.06, the middle
of the gap on either half of the set. The rim alone (the former cue) overlapped: bare skin
0.04-0.21, frames 0.05-0.38. Not-skin share of the worse cheek below the lenses: faces with glasses
0.00-0.27, the camera held at the eye 0.92.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from lifelike.types import Landmarks

__all__ = ["Glasses", "GlassesCues", "detect_glasses", "glasses_cues"]

log = logging.getLogger(__name__)

#: Pixels per unit of the canonical frame (unit = half the distance between the iris centres).
_UNIT = 40.0
#: Extent of the canonical frame in units: x in [-_X, _X], y in [_Y0, _Y1] (y down, eyes at y = 0).
_X, _Y0, _Y1 = 2.4, -1.4, 2.0


@dataclass(frozen=True)
class GlassesCues:
    """The detector's measurements on one face (:func:`glasses_cues`).

    Attributes
    ----------
    bridge : float
        The bar across the nose between the eyes (:func:`_bridge`): the luminance by which the
        strongest row stands out of its neighbours, median over the nose's width.
    bridge_row : float
        That row in the frame (px).
    ring : float
        The two eyes' mean rim strength (:func:`_ring`): the luminance step along each eye's most
        continuous rim.
    rings : (2,) tuple of float
        Each eye's (the subject's right, then left).
    tint : float
        The darker side's luminance just below the eye (under a lens) over the cheek's below where
        a rim can be.
    tints : (2,) tuple of float
        Each eye's.
    not_skin : (2,) tuple of float
        Share of each cheek box below the lenses whose colour is no skin's (:func:`_not_skin`).
    affine : (2, 3) float64
        Photo pixels -> the face-aligned frame.
    lum : (H, W) float32
        The face-frame luminance.
    curves : tuple of (n, 2) float
        Each eye's rim path in the frame (px).
    """

    bridge: float
    bridge_row: float
    ring: float
    rings: tuple[float, float]
    tint: float
    tints: tuple[float, float]
    not_skin: tuple[float, float]
    affine: np.ndarray = field(repr=False)
    lum: np.ndarray = field(repr=False)
    curves: tuple = field(repr=False)


@dataclass(frozen=True)
class Glasses:
    """Glasses found on a face.

    Attributes
    ----------
    present : bool
    tinted : bool
        Sunglasses (the lenses darken the skin behind them); False without glasses.
    confidence : float
        In [0, 1]: how far the evidence lies from the decision boundary (0.5 = on it).
    mask : (h, w) bool
        The frame and lens rims (dilated), empty without glasses; sunglasses cover the lenses.
    cues : GlassesCues
        The measured cues (rims, tint), for reports and tests.
    """

    present: bool
    tinted: bool
    confidence: float
    mask: np.ndarray
    cues: GlassesCues

    def summary(self) -> dict:
        """JSON-ready ``{present, tinted, confidence}``."""
        return {"present": bool(self.present), "tinted": bool(self.tinted), "confidence": round(float(self.confidence), 3)}


def _canonical(landmarks: Landmarks) -> np.ndarray:
    """``(2, 3)`` affine from photo pixels to the face-aligned frame (eyes at ``(-1, 0)``, ``(1, 0)`` units)."""
    from lifelike.face.landmarks import LEFT_EYE_CENTER, RIGHT_EYE_CENTER

    pts = landmarks.points[:, :2]
    right, left = pts[RIGHT_EYE_CENTER], pts[LEFT_EYE_CENTER]
    axis = left - right
    dist = max(float(np.linalg.norm(axis)), 1e-6)
    c, s = axis / dist
    k = 2.0 * _UNIT / dist
    rot = k * np.array([[c, s], [-s, c]])
    mid = 0.5 * (left + right)
    shift = np.array([_X * _UNIT, -_Y0 * _UNIT]) - rot @ mid
    return np.hstack([rot, shift[:, None]])


def _px(x: float, y: float) -> tuple[int, int]:
    """Canonical units -> canonical pixel (column, row)."""
    return int(round((x + _X) * _UNIT)), int(round((y - _Y0) * _UNIT))


def _ring(lum: np.ndarray, centre: np.ndarray, half: float, *, angles: int = 36, r0: float = 1.2,
          r1: float = 2.4, squash: float = 0.8, max_jump: float = 0.1) -> tuple[float, np.ndarray]:
    """The strength of the most continuous rim around one eye.

    Rays leave the eye's centre (``centre``, canonical px; ``half`` = half the eye's corner-to-corner
    width in px) at ``angles`` directions; along each, between ``r0`` and ``r1`` half-widths (the
    vertical axis squashed by ``squash``: lenses are wider than tall), the radial luminance step is
    measured. A rim is one continuous curve around the eye: dynamic programming finds the path
    through the directions (all but the top quarter, where the brows are) whose radius changes by at
    most ``max_jump`` half-widths from one direction to the next and whose steps sum highest. Pores,
    creases, a lid's corner and stray hairs are strong in a few directions only, so the path's
    *median* step is low on bare skin and the frame's contrast with glasses.

    Returns
    -------
    strength : float
        Median absolute luminance step along the path.
    curve : (n, 2) float
        The path in canonical px, one point per looked-at direction.
    """
    theta = np.linspace(0, 2 * np.pi, angles, endpoint=False)
    # y grows downward: the top quarter is around theta = 3 pi / 2. Order the rest as one arc.
    start = int(np.ceil(angles * 7 / 8))
    order = (start + np.arange(int(round(angles * 3 / 4)) + 1)) % angles
    theta = theta[order]
    radii = np.linspace(r0, r1, 40)
    d = np.stack([np.cos(theta), squash * np.sin(theta)], axis=1)
    unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    pts = centre + half * radii[None, :, None] * d[:, None, :]
    delta = 2.0
    ahead = (pts + delta * unit[:, None, :]).astype(np.float32)
    behind = (pts - delta * unit[:, None, :]).astype(np.float32)
    a = cv2.remap(lum, ahead[..., 0], ahead[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    b = cv2.remap(lum, behind[..., 0], behind[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    step = np.abs(a - b)
    jump = max(1, int(round(max_jump / (radii[1] - radii[0]))))
    n, m = step.shape
    score = step[0].copy()
    back = np.zeros((n, m), np.int64)
    for i in range(1, n):
        best = np.full(m, -np.inf)
        arg = np.zeros(m, np.int64)
        for k in range(-jump, jump + 1):
            shifted = np.full(m, -np.inf)
            if k >= 0:
                shifted[k:] = score[:m - k]
            else:
                shifted[:k] = score[-k:]
            better = shifted > best
            best[better] = shifted[better]
            arg[better] = (np.arange(m) - k)[better]
        score = best + step[i]
        back[i] = arg
    j = int(np.argmax(score))
    path = np.zeros(n, np.int64)
    for i in range(n - 1, -1, -1):
        path[i] = j
        j = back[i, j]
    along = step[np.arange(n), path]
    return float(np.median(along)), pts[np.arange(n), path]


def glasses_cues(pixels: np.ndarray, landmarks: Landmarks) -> GlassesCues:
    """The detector's measurements on one face.

    Returns
    -------
    GlassesCues
    """
    from lifelike.face.landmarks import LEFT_UPPER_EYELID, NOSE_TOP, RIGHT_UPPER_EYELID

    affine = full_affine = _canonical(landmarks)
    size = (int(round(2 * _X * _UNIT)), int(round((_Y1 - _Y0) * _UNIT)))
    px = np.ascontiguousarray(pixels, np.float32)
    # Sample the photo at about the frame's resolution first (a 16 MP face would alias).
    scale = float(np.hypot(*affine[:, 0]))
    if scale < 0.5:
        f = 0.5 / scale
        small = cv2.resize(px, (max(1, int(px.shape[1] / f)), max(1, int(px.shape[0] / f))),
                           interpolation=cv2.INTER_AREA)
        affine = affine.copy()
        affine[:, :2] *= f
        px = small
    warped = cv2.warpAffine(px, affine, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lum = cv2.GaussianBlur(warped @ np.array([0.299, 0.587, 0.114], np.float32), (0, 0), 1.0)
    lab = cv2.cvtColor(np.clip(warped, 0.0, 1.0), cv2.COLOR_RGB2LAB)
    pts = landmarks.points[:, :2] @ full_affine[:, :2].T + full_affine[:, 2]
    rings, tints, curves, not_skin = [], [], [], []
    for lid in (RIGHT_UPPER_EYELID, LEFT_UPPER_EYELID):
        a, b = pts[lid[0]], pts[lid[-1]]
        centre, half = 0.5 * (a + b), max(0.5 * float(np.linalg.norm(b - a)), 2.0)
        strength, curve = _ring(lum, centre, half)
        rings.append(strength)
        curves.append(curve)
        # Under the lens: just below the lower lid; the cheek: below where the rim can be.
        under = _median_box(lum, centre + [0, 0.55 * half], 0.7 * half, 0.25 * half)
        cheek = _median_box(lum, centre + [0, 3.0 * half], 0.7 * half, 0.35 * half)
        tints.append(under / max(cheek, 1e-3))
        not_skin.append(_not_skin(lab, centre + [0, 3.0 * half], 0.7 * half, 0.35 * half))
    bridge, row = _bridge(lum, float(pts[NOSE_TOP, 0]))
    return GlassesCues(bridge=bridge, bridge_row=row, ring=float(np.mean(rings)), rings=tuple(float(r) for r in rings), tint=float(min(tints)),
                       tints=tuple(float(t) for t in tints), not_skin=tuple(not_skin), affine=full_affine, lum=lum, curves=tuple(curves))


def _bridge(lum: np.ndarray, nose_x: float, *, half_width: float = 0.2, top: float = -0.8, bottom: float = 0.5,
            gap: int = 3) -> tuple[float, float]:
    """The bar a frame's bridge makes across the nose between the eyes.

    On the columns within ``half_width`` units of the nose's top (``nose_x``, frame px) and the rows
    ``top``..``bottom`` units from the eye line, each pixel's bar profile is its luminance against
    the mean of the pixels ``gap`` px above and below; its median over the columns, per row, is how
    much that row stands out over the nose's whole width (a dark or a light bar). Skin is smooth
    across the nose, and a crease, a pore or a stray hair covers only part of its width.

    Returns
    -------
    strength : float
        The largest absolute row median.
    row : float
        That row (frame px).
    """
    x0, x1 = int(round(nose_x - half_width * _UNIT)), int(round(nose_x + half_width * _UNIT)) + 1
    y0, y1 = _px(0.0, top)[1], _px(0.0, bottom)[1] + 1
    h, w = lum.shape
    x0, x1 = int(np.clip(x0, 0, w - 1)), int(np.clip(x1, 1, w))
    y0, y1 = max(y0, gap), min(y1, h - gap)
    if x1 <= x0 or y1 <= y0:
        return 0.0, float(y0)
    band = lum[y0 - gap:y1 + gap, x0:x1]
    bar = band[gap:-gap] - 0.5 * (band[:-2 * gap] + band[2 * gap:])
    med = np.abs(np.median(bar, axis=1))
    i = int(np.argmax(med))
    return float(med[i]), float(y0 + i)


def _median_box(img: np.ndarray, centre: np.ndarray, half_w: float, half_h: float) -> float:
    h, w = img.shape
    x0, x1 = int(np.clip(centre[0] - half_w, 0, w - 1)), int(np.clip(centre[0] + half_w, 1, w))
    y0, y1 = int(np.clip(centre[1] - half_h, 0, h - 1)), int(np.clip(centre[1] + half_h, 1, h))
    return float(np.median(img[y0:max(y1, y0 + 1), x0:max(x1, x0 + 1)]))


def _not_skin(lab: np.ndarray, centre: np.ndarray, half_w: float, half_h: float, *, min_chroma: float = 5.0,
              hue_deg: tuple[float, float] = (-15.0, 105.0)) -> float:
    """Share of a box's pixels (CIELAB, frame px) whose colour is no skin's: chroma at least
    ``min_chroma`` with a hue angle outside ``hue_deg`` (skin of every tone lies between red and
    yellow, 20-70 degrees on the labelled portraits; greys, and so greyscale photos, count as
    skin: they cannot be told apart). An empty box (off the frame) gives 0."""
    h, w = lab.shape[:2]
    x0, x1 = int(np.clip(centre[0] - half_w, 0, w)), int(np.clip(centre[0] + half_w, 0, w))
    y0, y1 = int(np.clip(centre[1] - half_h, 0, h)), int(np.clip(centre[1] + half_h, 0, h))
    box = lab[y0:y1, x0:x1].reshape(-1, 3)
    if box.shape[0] == 0:
        return 0.0
    chroma = np.hypot(box[:, 1], box[:, 2])
    hue = np.degrees(np.arctan2(box[:, 2], box[:, 1]))
    return float(np.mean((chroma >= min_chroma) & ((hue < hue_deg[0]) | (hue > hue_deg[1]))))


def detect_glasses(pixels: np.ndarray, landmarks: Landmarks, *, min_bridge: float = 0.06, min_rim: float = 0.04,
                   tint_ratio: float = 0.45, skin_free: float = 0.5) -> Glasses:
    """Glasses on the face of ``landmarks`` (see the module docstring for the cues).

    Parameters
    ----------
    pixels : (h, w, 3) float in [0, 1]
    landmarks : Landmarks
    min_bridge : float
        Glasses are present when a bar across the nose between the eyes stands out of the rows
        around it by at least this luminance (the median over the nose's width; bare skin
        0.00-0.045, frames 0.079-0.27 on the labelled portraits) ...
    min_rim : float
        ... and a continuous curve around the eyes makes at least this luminance step (the two
        eyes' mean of the median along it; the weakest frame, thin metal on a three-quarter face,
        0.054).
    tint_ratio : float
        Lenses that leave the skin under them darker than this fraction of the cheek are tinted.
    skin_free : float
        The evidence is kept while at most this share of the worse cheek below the lenses is not
        skin, and falls linearly to 0 when all of it is not (labelled portraits: faces with glasses
        0.00-0.27; a camera held at the eye 0.92; the far cheek of three-quarter and profile
        faces, which lies on the background, up to 0.84). The confidence, either way, shrinks
        toward 0.5 by the same factor: what the object hides is not known.

    Returns
    -------
    Glasses
    """
    shape = pixels.shape[:2]
    cues = glasses_cues(pixels, landmarks)
    visible = float(np.clip((1.0 - max(cues.not_skin)) / (1.0 - skin_free), 0.0, 1.0))
    evidence = min(cues.bridge / min_bridge, cues.ring / min_rim) * visible
    present = bool(evidence >= 1.0)
    confidence = float(1.0 / (1.0 + np.exp(-4.0 * np.log(max(evidence, 1e-3)))))
    confidence = confidence if present else 1.0 - confidence
    # A face hidden behind an object is uncertain either way.
    confidence = 0.5 + (confidence - 0.5) * visible
    tinted = bool(present and cues.tint < tint_ratio)
    mask = _frame_mask(cues, shape, tinted) if present else np.zeros(shape, bool)
    if present:
        log.info("glasses found (%s; bridge %.3f, rim %.3f, tint %.2f)", "tinted" if tinted else "clear",
                 cues.bridge, cues.ring, cues.tint)
    return Glasses(present=present, tinted=tinted, confidence=confidence, mask=mask, cues=cues)


def _frame_mask(cues: GlassesCues, shape: tuple[int, int], tinted: bool) -> np.ndarray:
    """The frame in the photo: both rim paths and the bridge between them, a frame's width wide
    (tinted lenses: the whole lenses)."""
    frame = np.zeros(cues.lum.shape, np.uint8)
    width = max(2, int(round(0.2 * _UNIT)))
    curves = [np.round(c).astype(np.int32) for c in cues.curves]
    for c in curves:
        cv2.polylines(frame, [c], True, 1, width)  # closed: the top rim runs between the path's ends
        if tinted:
            cv2.fillPoly(frame, [c], 1)
    # The bridge: from the right lens's innermost point to the left's.
    inner = [c[np.argmax(c[:, 0])] if i == 0 else c[np.argmin(c[:, 0])] for i, c in enumerate(curves)]
    cv2.line(frame, tuple(int(v) for v in inner[0]), tuple(int(v) for v in inner[1]), 1, width)
    full = cv2.warpAffine(frame, cues.affine, (shape[1], shape[0]), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return full.astype(bool)
