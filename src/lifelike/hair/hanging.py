"""A long beard hanging below the chin: its silhouette in the photo and the strands that fill it.

Section 3.6 densifies the hair area that the photo shows; a long beard's area runs out of the beard
zone (which ends a little below the jaw) over the neck and the clothes. Colour cannot tell it from
a sweater or the background below the chin, so :func:`hanging_beard` asks three more things of each
pixel below the chin: *hair texture* (fine ridges with one strong orientation: the structure
tensor's coherence at hair scale, ridge energy above the photo's noise, and a pattern that does not
repeat along its ridges as cloth's stripes and ribs do), *orientation* (the
ridges run down, within ``max_turn_deg`` of the face's down axis) and *continuity* (connected to the
chin's hair), and of the whole silhouette a *bounded width that does not spread* downward (clothes
and background run across the frame). Where it is not sure, it answers None and nothing extra grows.
:func:`hanging_strands` then grows strands from the chin's roots along the direction field to the
silhouette's lower edge, with gravity, leaving the skin (Eq. (3.7)'s elevation: the offset along the
surface normal grows with the length).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from lifelike.face.landmarks import IBUG68
from lifelike.types import Landmarks

from .facial import FACIAL_REGIONS, FacialHair
from .realism import StrandSet
from .strand_model import GRAVITY_ALPHA_DEG
from .zones import BEARD, face_axes

__all__ = ["HangingBeard", "hanging_beard", "hanging_strands"]

log = logging.getLogger(__name__)

CHIN = FACIAL_REGIONS.index("chin")


@dataclass(frozen=True)
class HangingBeard:
    """The silhouette of a beard hanging below the beard zone.

    Attributes
    ----------
    mask : (hb, wb) bool
        The beard's pixels (chin seed and the hanging part), box pixels at ``1 / scale``.
    origin : (2,) float
        Photo ``(x, y)`` of the box's pixel (0, 0).
    scale : float
        Photo pixels per box pixel.
    direction : (hb, wb) float
        Hair direction (radians, pointing down the face) of every box pixel.
    top : float
        Photo row of the beard zone's lower edge under the chin.
    length : float
        How far the silhouette hangs below ``top``, photo pixels.
    """

    mask: np.ndarray
    origin: np.ndarray
    scale: float
    direction: np.ndarray
    top: float
    length: float


def _tensor(grey: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coherence ``((l1 - l2) / (l1 + l2))^2``, hair direction (along the ridges, radians mod pi)
    and fine-ridge energy (band-pass power) at integration scale ``sigma``."""
    # The tensor of the band-passed photo: hair-scale ridges only (folds, shading and a
    # silhouette's one edge carry little of it).
    band = _band(grey)
    gx = cv2.Sobel(band, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(band, cv2.CV_32F, 0, 1, ksize=3)
    jxx, jyy, jxy = (cv2.GaussianBlur(a, (0, 0), sigma) for a in (gx * gx, gy * gy, gx * gy))
    root = np.sqrt((jxx - jyy) ** 2 + 4 * jxy ** 2)
    coherence = (root / np.maximum(jxx + jyy, 1e-12)) ** 2
    hair_dir = (0.5 * np.arctan2(2 * jxy, jxx - jyy) + np.pi / 2) % np.pi
    energy = cv2.GaussianBlur(band * band, (0, 0), sigma)
    return coherence, hair_dir, energy


def hanging_beard(pixels: np.ndarray, landmarks: Landmarks, facial: FacialHair | None, label: np.ndarray, *,
                  scale: float = 1.0, reach: float = 1.2, min_length: float = 0.08, max_turn_deg: float = 35.0,
                  spread: float = 1.15, min_texture: float = 0.5, min_energy: float = 0.1, repeat: float = 0.04,
                  max_repeat: float = 0.5) -> HangingBeard | None:
    """Find a beard that hangs below the beard zone (None when there is none or it is not sure).

    Parameters
    ----------
    pixels : (h, w, 3) float
    landmarks : Landmarks
    facial : FacialHair or None
        The region verdicts: only a chin with hair can hang.
    label : (h, w) int8
        The hair zones (:class:`lifelike.hair.zones.HairZones` ``label``).
    scale : float
        Photo pixels per analysed pixel (the orientation maps' working scale).
    reach : float
        Deepest silhouette looked for, face sizes below the chin.
    min_length : float
        A silhouette hanging less than this (face sizes) below the zone is not a long beard.
    max_turn_deg : float
        Hair below the chin runs within this angle of the face's down axis.
    spread : float
        A row of the silhouette wider than this times its width at the zone's edge is clothes or
        background: the silhouette ends above it.
    min_texture : float
        Hair's ridge energy is at least this times the photo's noise (the 10th percentile of the
        energy below the zone): flat, blurred or clipped areas, whose coherence is a ratio of
        almost nothing, are not hair. Not a fraction of the chin's energy: that is set by the skin
        behind the short hairs, and a beard hanging over cloth of its own colour has a hundredth
        of it at the same coherence; not the cloth's median: a knit's ribs carry more than a dark
        beard over them.
    min_energy : float
        ... and at least this times the median energy of the coherent, downward pixels below the
        zone (the hanging hair's own): the rim where the tensor's window only touches hair is not hair.
    repeat, max_repeat : float
        Pixels whose band-passed pattern ``repeat`` face sizes ahead and behind along the ridge
        correlates above ``max_repeat`` are cloth (stripes, ribs, corduroy: straight parallel
        ridges over long runs), not hair, however coherent and downward.
    """
    if facial is None or not facial.regions["chin"].hair:
        return None
    pts = landmarks.points[:, :2]
    face = landmarks.face_size
    chin_px = facial.where == CHIN
    if not chin_px.any():
        return None
    ys, xs = np.nonzero(chin_px)
    jaw_w = float(np.linalg.norm(pts[IBUG68[0]] - pts[IBUG68[16]]))
    cx = float(pts[IBUG68[8], 0])
    h, w = label.shape
    x0, x1 = int(max(cx - 0.8 * jaw_w, 0)), int(min(cx + 0.8 * jaw_w, w))
    y0, y1 = int(ys.min()), int(min(pts[IBUG68[8], 1] + reach * face, h))
    if y1 - y0 < 8 or x1 - x0 < 8:
        return None
    k = max(1.0, float(scale))
    size = (max(1, int(round((x1 - x0) / k))), max(1, int(round((y1 - y0) / k))))
    crop = cv2.resize(np.ascontiguousarray(pixels[y0:y1, x0:x1], np.float32), size, interpolation=cv2.INTER_AREA)
    grey = crop @ np.array([0.299, 0.587, 0.114], np.float32)
    seed = cv2.resize((chin_px[y0:y1, x0:x1]).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    zone = cv2.resize((label[y0:y1, x0:x1] == BEARD).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    wface = face / k
    coh, hair_dir, energy = _tensor(grey, 0.012 * wface)
    _, down = face_axes(pts)
    turn = np.abs((hair_dir - np.arctan2(down[1], down[0]) + np.pi / 2) % np.pi - np.pi / 2)
    top_row = _zone_bottom(zone, seed)
    below = np.arange(size[1])[:, None] > top_row
    coherent = coh >= 0.6 * np.median(coh[seed])
    # Cloth's stripes and ribs repeat along their ridges; hair waves and ends (section 3.6's texture).
    regular = _repeats(grey, hair_dir, repeat * wface, 0.012 * wface) > max_repeat
    down_hair = coherent & (turn <= np.deg2rad(max_turn_deg)) & ~regular
    least = _energy_floor(energy[below & np.ones_like(seed)], energy[down_hair & below], min_texture, min_energy)
    hairlike = down_hair & (energy >= least)
    dense = cv2.GaussianBlur(hairlike.astype(np.float32), (0, 0), 0.02 * wface) > 0.5
    middle = np.clip(np.round((cx - x0 + np.array([-0.15, 0.15]) * jaw_w) / k).astype(int), 0, size[0] - 1)
    mask = _connected_below(dense | seed, seed, zone, spread, wface, jaw_w / k, (int(middle[0]), int(middle[1])))
    if mask is None:
        return None
    below = np.nonzero(mask.any(axis=1))[0]
    length = float((below.max() - top_row) * k) if below.size else 0.0
    if length < min_length * face:
        log.info("hanging beard: none (%.3f face sizes below the zone)", length / face)
        return None
    direction = np.where(np.sin(hair_dir) * down[1] + np.cos(hair_dir) * down[0] < 0, hair_dir + np.pi, hair_dir)
    log.info("hanging beard: %.3f face sizes below the zone", length / face)
    return HangingBeard(mask=mask, origin=np.array([x0, y0], float), scale=k, direction=direction,
                        top=float(y0 + top_row * k), length=length)


def _energy_floor(below: np.ndarray, hair: np.ndarray, texture: float, own: float) -> float:
    """The least ridge energy of hair below the zone: ``texture`` times the photo's noise (the
    10th percentile of the energy of every pixel ``below`` the zone: the least textured tenth, the
    cloth's weave or the neck's pores, whatever pattern the cloth has on top) or ``own`` times the
    median of the coherent, downward, non-repeating ones ``hair`` (the hanging hair itself),
    whichever is larger; inf without pixels below."""
    if below.size == 0:
        return float("inf")
    return max(texture * float(np.percentile(below, 10)), own * float(np.median(hair)) if hair.size else 0.0)


def _repeats(grey: np.ndarray, direction: np.ndarray, dist: float, sigma: float) -> np.ndarray:
    """Correlation of the band-passed photo ``dist`` pixels ahead and behind along the ridge
    ``direction``, averaged over Gaussian windows ``sigma``: about 1 for cloth whose stripes or ribs
    run straight and parallel over long runs, about 0 for hair (strands wave, cross and end)."""
    band = _band(grey)
    yy, xx = np.indices(band.shape, dtype=np.float32)
    dx, dy = (np.cos(direction) * dist).astype(np.float32), (np.sin(direction) * dist).astype(np.float32)
    ahead, behind = (cv2.remap(band, xx + t * dx, yy + t * dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
                     for t in (1.0, -1.0))
    # The windows are wide: their sums at half resolution, the ratio brought back.
    half = (max(1, band.shape[1] // 2), max(1, band.shape[0] // 2))
    num, aa, bb = (cv2.GaussianBlur(cv2.resize(a * b, half, interpolation=cv2.INTER_AREA), (0, 0), sigma / 2)
                   for a, b in ((ahead, behind), (ahead, ahead), (behind, behind)))
    corr = num / np.maximum(np.sqrt(aa * bb), 1e-12)
    return cv2.resize(corr, band.shape[::-1], interpolation=cv2.INTER_LINEAR)


def _band(grey: np.ndarray) -> np.ndarray:
    """The photo band-passed to hair-scale ridges (Gaussian 0.7 px minus 2 px)."""
    return cv2.GaussianBlur(grey, (0, 0), 0.7) - cv2.GaussianBlur(grey, (0, 0), 2.0)


def _zone_bottom(zone: np.ndarray, seed: np.ndarray) -> int:
    """Box row of the beard zone's lower edge under the chin (the lowest row of the chin's columns)."""
    cols = np.nonzero(seed.any(axis=0))[0]
    rows = np.nonzero(zone[:, cols].any(axis=1))[0]
    return int(rows.max()) if rows.size else int(np.nonzero(seed.any(axis=1))[0].max())


def _connected_below(cand: np.ndarray, seed: np.ndarray, zone: np.ndarray, spread: float, face: float,
                     jaw: float, centre: tuple[int, int]) -> np.ndarray | None:
    """The candidate pixels connected to the chin's hair, holes filled; below the zone, in each row, only the
    runs that overlap the chin's middle columns ``centre = (lo, hi)`` (a beard hangs from the
    chin, a collar beside it),
    cut at the first row whose run is empty, touches the box's sides, is wider than the jaw
    (``jaw`` box pixels) or than ``spread`` times the widest row within 0.1 face sizes (``face``
    box pixels) below the zone."""
    n, lab = cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)
    keep = np.unique(lab[seed & cand])
    keep = keep[keep > 0]
    if keep.size == 0:
        return None
    mask = ndimage.binary_fill_holes(np.isin(lab, keep))  # a silhouette: gaps inside it are beard
    top = _zone_bottom(zone, seed)
    first = range(top, min(top + int(round(0.1 * face)) + 1, mask.shape[0]))
    bound = min(spread * max(int(_run(mask[r], centre).sum()) for r in first), jaw)
    end = top
    for r in range(top + 1, mask.shape[0]):
        run = _run(mask[r], centre)
        mask[r] = run
        if not run.any() or run.sum() > bound or run[0] or run[-1]:
            break
        end = r
    mask[end + 1:] = False
    return mask


def _run(row: np.ndarray, at: tuple[int, int]) -> np.ndarray:
    """The contiguous runs of ``row`` that overlap columns ``at = (lo, hi)`` (all False when none)."""
    n, lab = cv2.connectedComponents(row.astype(np.uint8)[None, :], connectivity=4)
    keep = np.unique(lab[0, at[0]:at[1] + 1])
    return np.isin(lab[0], keep[keep > 0])


def hanging_strands(beard: HangingBeard, attach, rng: np.random.Generator, *, width: float,
                    face: float, elevation_deg: float = 20.0, gravity: float = 0.5, step: float = 2.0,
                    coverage: float = 1.5, max_strands: int = 1500, min_inside: float = 0.9) -> StrandSet:
    """Strands from the chin's hair down along the direction field to the silhouette's edge.

    Roots: pixels of the silhouette within 0.08 face sizes above the zone's lower edge (the chin's
    hair), in the columns of its first hanging row, drawn by ``rng``. Each root follows ``beard.direction`` in steps of ``step`` box pixels
    until it leaves the silhouette; the strand's chord runs to that end. Its growth direction leaves
    the skin at ``elevation_deg`` along the root's normal less the normal's part across the chord in
    the image (the offset from the skin grows with the length: the beard's volume) and its length is solved so that, with gravity ``gravity``
    (Eq. (3.7)), its tip projects at the end of its chord. As many strands as cover the silhouette's
    hanging area ``coverage`` times over with strands ``width`` wide (at most ``max_strands``);
    a strand is kept when at least ``min_inside`` of its projected points lie in the silhouette.

    Parameters
    ----------
    attach : callable
        Photo ``(n, 2)`` -> ``(roots (n, 3), normals (n, 3), ok (n,) bool)``.
    """
    k, mask = beard.scale, beard.mask
    top = (beard.top - beard.origin[1]) / k
    below = mask[min(int(np.floor(top)) + 1, mask.shape[0] - 1)]
    rows, cols = np.nonzero(mask & below[None, :] & (np.arange(mask.shape[0])[:, None] >= top - 0.08 * face / k)
                            & (np.arange(mask.shape[0])[:, None] <= top))
    hanging = int(np.sum(mask[int(np.ceil(top)):]))
    want = int(min(max_strands, coverage * hanging * k * k / max(width * beard.length * 0.6, 1e-9)))
    if rows.size == 0 or want <= 0:
        return _strand_set(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), width, gravity)
    pick = rng.choice(rows.size, min(want, rows.size), replace=rows.size < want)
    start = np.column_stack([cols[pick], rows[pick]]).astype(float)
    end = _follow(mask, beard.direction, start, step, top)
    far = end[:, 1] - start[:, 1] > 0.25 * beard.length / k
    start, end = start[far], end[far]
    roots, normals, ok = attach(beard.origin + start * k)
    chord = (end - start)[ok] * k
    roots, normals = roots[ok], normals[ok]
    span = np.linalg.norm(chord, axis=1)
    u = np.column_stack([chord / np.maximum(span[:, None], 1e-9), np.zeros(len(span))])
    b = np.deg2rad(elevation_deg)
    # Off the skin along the normal, less its part across the chord in the image (which would
    # fan the strands out of the silhouette where the jaw's normals point sideways).
    across = np.column_stack([-u[:, 1], u[:, 0], np.zeros(len(span))])
    lift = normals - np.sum(normals * across, axis=1, keepdims=True) * across
    n = u * np.cos(b) + lift * np.sin(b)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    a = np.deg2rad(GRAVITY_ALPHA_DEG)
    reach = np.sum((n[:, :2] + 0.5 * gravity * np.array([0.0, np.cos(a)])) * u[:, :2], axis=1)
    length = span / np.maximum(reach, 0.2)
    grown = _strand_set(roots, normals, n, length, width, gravity)
    return grown.take(np.nonzero(_inside(beard, grown, top) >= min_inside)[0])


def _inside(beard: HangingBeard, grown: StrandSet, top: float) -> np.ndarray:
    """``(S,)``: share of each strand's projected points inside the silhouette (or above its top)."""
    if grown.n_strands == 0:
        return np.zeros(0)
    uv = (grown.points()[..., :2] - beard.origin) / beard.scale
    h, w = beard.mask.shape
    ij = np.round(uv).astype(int)
    ok = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
    ij = np.clip(ij, 0, [w - 1, h - 1])
    on = ok & (beard.mask[ij[..., 1], ij[..., 0]] | (uv[..., 1] <= top))
    return on.mean(axis=1)


def _strand_set(roots, normals, direction, length, width: float, gravity: float) -> StrandSet:
    s = len(length)
    return StrandSet(roots=roots, normals=normals, direction=direction, length=length, width=np.full(s, width),
                     radius=np.zeros(s), theta=np.zeros(s), gravity=np.full(s, gravity),
                     region=np.full(s, BEARD, np.int64), added=np.ones(s, bool))


def _follow(mask: np.ndarray, direction: np.ndarray, start: np.ndarray, step: float, top: float) -> np.ndarray:
    """Box ``(n, 2)``: where each start point, stepping along ``direction``, leaves ``mask``
    below row ``top`` (streamlines of the direction field, all points at once)."""
    h, w = mask.shape
    p = start.copy()
    alive = np.ones(len(p), bool)
    for _ in range(int(2 * h / step)):
        if not alive.any():
            break
        ij = np.clip(np.round(p[alive]).astype(int), 0, [w - 1, h - 1])
        ang = direction[ij[:, 1], ij[:, 0]]
        q = p[alive] + step * np.column_stack([np.cos(ang), np.sin(ang)])
        qi = np.round(q).astype(int)
        inside = (qi[:, 0] >= 0) & (qi[:, 0] < w) & (qi[:, 1] >= 0) & (qi[:, 1] < h)
        inside[inside] = mask[qi[inside, 1], qi[inside, 0]] | (qi[inside, 1] <= top)
        idx = np.nonzero(alive)[0]
        p[idx[inside]] = q[inside]
        alive[idx[~inside]] = False
    return p
