"""Facial hair by region: is there hair on the moustache, the chin, each cheek and jaw, and how much.

Once the hairs are traced, and before any strand is fitted, each lower-face region is compared
with the person's own skin (the upper cheeks beside the nose, which no beard covers), as the
thesis's zones (section 3.3) read with what a photo of skin shows:

* *colour*: the share of the region's pixels whose smoothed CIELAB colour lies farther from the
  skin's median than the skin's own spread allows (dark, grey, white or red hair alike);
* *texture*: the share of the region's pixels on hair centre lines in ``H`` (Eq. 3.4), whose
  threshold already adapts to the person's skin (2.5 x the median response on bare skin), less
  the ridges of traces longer than any facial hair: a shadow under the lip or the nose has colour
  contrast but no ridges, hair has ridges, and scalp strands over the face or a straw are long.

The texture decides (the colour share is reported as the region's coverage). Ridges on the chin
that mostly run along the jaw's contour are the jaw's silhouette and the shading or scalp hair
beyond it (a face looking down, hair falling behind the jaw), not a beard, whose hairs cross the
contour at every angle; and a beard grows on the face: a chin whose ridges all lie beyond the
jaw contour (the neck's shading, scalp hair falling across the neck, a collar) has no hair.
A beard is continuous with the chin or the upper lip: cheek
and jaw hair without hair on the chin or the moustache is scalp hair falling over the face border,
a hand or a collar, not a beard, and so is cheek hair on one side only without the chin.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from lifelike.face.landmarks import IBUG68
from lifelike.types import FaceMasks, Landmarks

from .zones import BEARD, MOUSTACHE, face_axes

__all__ = ["FACIAL_REGIONS", "RegionHair", "FacialHair", "facial_hair_regions", "skin_reference"]

#: The lower-face regions decided one by one.
FACIAL_REGIONS = ("moustache", "chin", "right_cheek", "left_cheek")


@dataclass(frozen=True)
class RegionHair:
    """The verdict on one lower-face region.

    Attributes
    ----------
    hair : bool
        The region has hair (strands grow there).
    coverage : float
        Share of its pixels whose colour differs from the skin's.
    texture : float
        Share of its pixels on ridges of ``H``.
    along_jaw : float
        Share of its ridge pixels whose hair direction ``O`` runs within ``jaw_angle_deg`` of the
        jaw contour's direction at the nearest jaw point (NaN when not measured).
    on_face : float
        Share of its pixels inside the jaw contour that lie on ridges (NaN when not measured).
    beard_coloured : float
        A cheek's: share of its pixels on the face below the mouth corners whose colour is nearer
        the chin's hair than the skin and differs from the skin (NaN when not measured).
    """

    hair: bool
    coverage: float
    texture: float
    along_jaw: float = float("nan")
    on_face: float = float("nan")
    beard_coloured: float = float("nan")


@dataclass(frozen=True)
class FacialHair:
    """Facial hair found per region.

    Attributes
    ----------
    present : bool
        Any lower-face region has hair.
    kind : str
        ``none``, ``moustache``, ``goatee`` (chin, with or without a moustache), ``beard``
        (cheeks and chin).
    regions : dict of str to RegionHair
        The verdict per region of :data:`FACIAL_REGIONS`.
    allowed : (h, w) bool
        Beard and moustache zone pixels in regions with hair (strands grow only there).
    where : (h, w) int8
        Index into :data:`FACIAL_REGIONS` of every beard-zone pixel, -1 elsewhere.
    differs : (h, w) bool
        Pixels of ``allowed`` whose colour differs from the skin's: the hair's area where single
        hairs do not separate (section 3.6's densification fills it).
    strands : dict
        Strands per region, filled by the hair stage.
    """

    present: bool
    kind: str
    regions: dict[str, RegionHair]
    allowed: np.ndarray
    where: np.ndarray
    differs: np.ndarray
    strands: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready ``{present, kind, coverage, strands}``."""
        return {"present": bool(self.present), "kind": self.kind,
                "coverage": {k: round(float(v.coverage), 3) if v.hair else 0.0 for k, v in self.regions.items()},
                "strands": dict(self.strands)}


def skin_reference(landmarks: Landmarks, masks: FaceMasks, free: np.ndarray) -> np.ndarray:
    """``(h, w) bool``: the upper cheeks beside the nose, between the eyes' and the nose's base
    levels, on ``free`` pixels (no hair zone, no glasses): skin that no beard covers."""
    pts = landmarks.points[:, :2]
    face = landmarks.face_size
    eyes_mid, down = face_axes(pts)
    side = np.array([-down[1], down[0]])
    yy, xx = np.indices(masks.face.shape)
    rel = np.stack([xx - eyes_mid[0], yy - eyes_mid[1]], axis=-1)
    along, across = rel @ down, np.abs(rel @ side)
    nose_len = float((pts[IBUG68[33]] - eyes_mid) @ down)
    cheek = (masks.face & free & (along > 0.25 * nose_len) & (along < 0.6 * nose_len) & (across > 0.12 * face)
             & (across < 0.25 * face))
    return cheek if cheek.sum() >= 50 else masks.face & free


def facial_hair_regions(pixels: np.ndarray, landmarks: Landmarks, masks: FaceMasks, label: np.ndarray,
                        hair: np.ndarray, skin: np.ndarray, orientation: np.ndarray | None = None, *,
                        min_ridges: float = 0.06, cheek_ridges: float = 0.035, colour_floor: float = 10.0,
                        colour_spread: float = 3.0, max_along_jaw: float = 0.6,
                        jaw_angle_deg: float = 20.0, min_on_face: float = 0.01,
                        cheek_colour: float = 0.5) -> FacialHair:
    """Decide per region whether there is facial hair (see the module docstring).

    Parameters
    ----------
    pixels : (h, w, 3) float
    landmarks, masks
    label : (h, w) int8
        :attr:`lifelike.hair.zones.HairZones.label`.
    hair : (h, w) bool
        ``H`` at the photo's resolution, less the ridges of over-long traces.
    skin : (h, w) bool
        The skin reference (:func:`skin_reference`).
    orientation : (h, w) float, optional
        ``O`` (Eq. 3.3) at the photo's resolution, radians in ``[0, pi)``; without it the chin's
        ridges are not compared with the jaw.
    min_ridges : float
        The moustache or the chin has hair when at least this share of its pixels lies on hair
        centre lines of ``H`` (bare skin: 0-6 %, pores, creases and the lip edge; a beard
        chin 7-22 %, measured on the labelled portraits).
    cheek_ridges : float
        A cheek and jaw has hair at this share, half the above, when the chin or the moustache
        has hair (a beard thins out toward the cheeks; a cheek alone is never a beard).
    colour_floor, colour_spread : float
        A pixel differs from the skin when its CIELAB distance from the skin's median exceeds
        ``max(colour_floor, colour_spread x`` the skin's median distance``)``: 10 is a colour
        difference anyone sees; the spread covers the skin's own mottling and shading. The share
        of such pixels is the region's reported ``coverage``.
    max_along_jaw, jaw_angle_deg : float
        The chin has no hair when more than ``max_along_jaw`` of its ridge pixels run within
        ``jaw_angle_deg`` of the jaw contour (uniform directions give 0.22; on the labelled
        portraits beards and goatees 0.00-0.40, a face looking down whose "chin" is the neck's
        shading and scalp hair 0.81).
    min_on_face : float
        The chin has no hair when under this share of its pixels inside the jaw contour are ridges
        (labelled portraits: beards and goatees 0.025-0.23; two clean chins with every ridge
        below the jaw 0.000-0.003).
    cheek_colour : float
        With chin hair, a cheek under ``cheek_ridges`` has hair when this share of its face
        below the mouth corners has the chin's hair colour (:func:`_beard_coloured`): a dense
        beard continues along the jaw in one colour, a goatee's cheeks are skin (labelled
        portraits: goatees 0.00-0.16, beards 0.08-1.00, a short dense beard on dark skin 0.87-0.96).

    Returns
    -------
    FacialHair
    """
    rows, cols = np.nonzero(np.isin(label, (BEARD, MOUSTACHE)) | skin)
    if rows.size == 0:
        return FacialHair(False, "none", {k: RegionHair(False, 0.0, 0.0) for k in FACIAL_REGIONS},
                          np.zeros(label.shape, bool), np.full(label.shape, -1, np.int8), np.zeros(label.shape, bool))
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    box = (slice(r0, r1), slice(c0, c1))
    lab, skin_lab, differs = _colour(pixels[box], skin[box], colour_floor, colour_spread)
    parts = _parts(landmarks, label[box], (r0, c0))
    regions = {}
    for name, part in parts.items():
        n = int(part.sum())
        cov = float(differs[part].mean()) if n else 0.0
        tex = float(hair[box][part].mean()) if n else 0.0
        regions[name] = RegionHair(hair=bool(n and tex >= min_ridges), coverage=cov, texture=tex)
    jaw_in = _inside_jaw(landmarks, differs.shape, (r0, c0))
    regions["chin"] = _chin(regions["chin"], landmarks, hair[box], parts["chin"], jaw_in,
                            None if orientation is None else orientation[box], (r0, c0), max_along_jaw,
                            jaw_angle_deg, min_on_face)
    lower = _below_mouth_corners(landmarks, differs.shape, (r0, c0)) & jaw_in
    beardish = _beard_coloured(lab, skin_lab, differs, hair[box] & parts["chin"]) if regions["chin"].hair else None
    area = _cheeks(regions, parts, lower, beardish, differs, cheek_ridges, cheek_colour)
    return _verdict(regions, parts, area, label.shape, box)


def _cheeks(regions: dict, parts: dict, lower: np.ndarray, beardish: np.ndarray | None, differs: np.ndarray,
            cheek_ridges: float, cheek_colour: float) -> np.ndarray:
    """Decide the two cheeks in ``regions`` (updated in place) by their ridges or, with chin hair,
    by the share of ``beardish`` pixels on their ``lower`` face. Returns the hair's area: ``differs``,
    but ``beardish`` on a cheek found by its colour alone (there the shading differs from the skin
    too)."""
    centre = regions["chin"].hair or regions["moustache"].hair
    area = differs.copy()
    for name in ("right_cheek", "left_cheek"):
        # Cheek hair belongs to a beard only with hair on the chin or the upper lip.
        low = parts[name] & lower
        share = float(beardish[low].mean()) if beardish is not None and low.any() else float("nan")
        by_colour = regions[name].texture < cheek_ridges and share >= cheek_colour
        if by_colour:  # the beard's area there is its colour, not the shading that differs from the skin
            area[parts[name]] = beardish[parts[name]]
        has = regions[name].texture >= cheek_ridges or by_colour
        regions[name] = replace(regions[name], beard_coloured=share, hair=bool(centre and has))
    return area


def _verdict(regions: dict, parts: dict, differs: np.ndarray, shape: tuple[int, int], box) -> FacialHair:
    """The regions' verdicts laid out over the photo (``box``: the analysed box's slices)."""
    allowed = np.zeros(shape, bool)
    where = np.full(shape, -1, np.int8)
    for k, (name, part) in enumerate(parts.items()):
        where[box][part] = k
        if regions[name].hair:
            allowed[box] |= part
    cheeks = regions["right_cheek"].hair or regions["left_cheek"].hair
    kind = ("beard" if cheeks else "goatee" if regions["chin"].hair else
            "moustache" if regions["moustache"].hair else "none")
    full = np.zeros(shape, bool)
    full[box] = differs
    return FacialHair(present=kind != "none", kind=kind, regions=regions, allowed=allowed, where=where,
                      differs=full & allowed)


def _chin(chin: RegionHair, landmarks: Landmarks, hair: np.ndarray, part: np.ndarray, jaw_in: np.ndarray,
          orientation: np.ndarray | None, origin: tuple[int, int], max_along_jaw: float, jaw_angle_deg: float,
          min_on_face: float) -> RegionHair:
    """The chin's verdict after the jaw tests: no hair when its ridges run along the jaw contour
    (more than ``max_along_jaw`` of them) or when under ``min_on_face`` of its pixels inside the
    jaw contour are ridges (all its hair lies beyond the face)."""
    if orientation is not None:
        along = _along_jaw(landmarks, orientation, hair & part, origin, jaw_angle_deg)
        chin = replace(chin, along_jaw=along, hair=bool(chin.hair and not along > max_along_jaw))
    inside = jaw_in & part
    on_face = float(hair[inside].mean()) if inside.any() else 0.0
    return replace(chin, on_face=on_face, hair=bool(chin.hair and on_face >= min_on_face))


def _beard_coloured(lab: np.ndarray, skin_lab: np.ndarray, differs: np.ndarray,
                    chin_hair: np.ndarray) -> np.ndarray | None:
    """Pixels that differ from the skin and lie nearer (CIELAB) the chin's ridge pixels' median
    colour than the skin's; None with fewer than 20 such ridge pixels."""
    if chin_hair.sum() < 20:
        return None
    near_beard = np.linalg.norm(lab - np.median(lab[chin_hair], axis=0), axis=-1)
    return differs & (near_beard < np.linalg.norm(lab - skin_lab, axis=-1))


def _colour(pixels: np.ndarray, skin: np.ndarray, floor: float,
            spread_factor: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smoothed CIELAB image, the ``skin`` pixels' median colour, and the pixels whose colour
    lies farther from it than ``max(floor, spread_factor x`` their median distance from it``)``."""
    lab = cv2.medianBlur(cv2.cvtColor(np.ascontiguousarray(pixels, np.float32), cv2.COLOR_RGB2LAB), 5)
    ref = lab[skin]
    med = np.median(ref, axis=0)
    spread = float(np.median(np.linalg.norm(ref - med, axis=1)))
    return lab, med, np.linalg.norm(lab - med, axis=-1) > max(floor, spread_factor * spread)


def _below_mouth_corners(landmarks: Landmarks, shape: tuple[int, int], origin: tuple[int, int]) -> np.ndarray:
    """``(h, w) bool``: below the mouth corners' level across the face, in the box at ``origin``."""
    pts = landmarks.points[:, :2] - np.array([origin[1], origin[0]], float)
    eyes_mid, down = face_axes(pts)
    yy, xx = np.indices(shape)
    along = np.stack([xx - eyes_mid[0], yy - eyes_mid[1]], axis=-1) @ down
    return along > float((pts[IBUG68[[48, 54]]].mean(axis=0) - eyes_mid) @ down)


def _along_jaw(landmarks: Landmarks, orientation: np.ndarray, ridges: np.ndarray, origin: tuple[int, int],
               angle_deg: float) -> float:
    """Share of the ``ridges`` pixels whose ``orientation`` lies within ``angle_deg`` of the jaw
    contour's direction (iBUG points 0-16) at its nearest point; NaN without ridges."""
    ys, xs = np.nonzero(ridges)
    if ys.size == 0:
        return float("nan")
    jaw = landmarks.points[IBUG68[:17], :2] - np.array([origin[1], origin[0]], float)
    t = np.linspace(0.0, 1.0, 8, endpoint=False)[None, :, None]
    dense = (jaw[:-1, None] + t * (jaw[1:] - jaw[:-1])[:, None]).reshape(-1, 2)
    seg = np.repeat(np.diff(jaw, axis=0), t.shape[1], axis=0)
    _, nearest = cKDTree(dense).query(np.stack([xs, ys], axis=1))
    tangent = np.arctan2(seg[nearest, 1], seg[nearest, 0])
    diff = np.abs((orientation[ys, xs] - tangent + np.pi / 2) % np.pi - np.pi / 2)
    return float(np.mean(diff <= np.deg2rad(angle_deg)))


def _inside_jaw(landmarks: Landmarks, shape: tuple[int, int], origin: tuple[int, int]) -> np.ndarray:
    """``(h, w) bool``: inside the polygon of the jaw contour (iBUG points 0-16, closed across the
    face at the ears' level), in the box at ``origin``."""
    jaw = landmarks.points[IBUG68[:17], :2] - np.array([origin[1], origin[0]], float)
    out = np.zeros(shape, np.uint8)
    cv2.fillPoly(out, [np.round(jaw).astype(np.int32)], 1)
    return out.astype(bool)


def _parts(landmarks: Landmarks, label: np.ndarray, origin: tuple[int, int]) -> dict:
    """The beard zone split into moustache, chin (below the lower lip, within the mouth's width)
    and the two cheeks and jaws (the rest, by side)."""
    pts = landmarks.points[:, :2] - np.array([origin[1], origin[0]], float)
    eyes_mid, down = face_axes(pts)
    side = np.array([-down[1], down[0]])
    yy, xx = np.indices(label.shape)
    rel = np.stack([xx - eyes_mid[0], yy - eyes_mid[1]], axis=-1)
    along, across = rel @ down, rel @ side
    lip = float((pts[IBUG68[57]] - eyes_mid) @ down)
    mouth = pts[IBUG68[[48, 54]]]
    centre = float((mouth.mean(axis=0) - eyes_mid) @ side)
    half = 0.6 * float(np.linalg.norm(mouth[1] - mouth[0]))
    beard = label == BEARD
    chin = beard & (along > lip) & (np.abs(across - centre) < half)
    rest = beard & ~chin
    right = rest & (across < centre)
    return {"moustache": label == MOUSTACHE, "chin": chin, "right_cheek": right, "left_cheek": rest & ~right}
