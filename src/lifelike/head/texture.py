"""A clean skin texture for the head: glasses, stray hair and background out, a hair cap on the scalp.

The head's colour map is read from the photo (thesis section 5.5: the character's texture), but a
photo also shows what is not skin: glasses frames and dark lenses, hair falling over the forehead
and, beyond the face's landmark oval, the background. :func:`clean_texture` prepares the images
the bake reads (:func:`lifelike.head.bake.bake_maps`):

* **glasses** (:func:`glasses_mask`, the one place the head asks for them): the frames and, for
  dark lenses, the lens area are filled in the photo and in the de-lit albedo with the colour of
  the skin around them and its grain, the photo's shaded by the lighting (Eq. (2.1),
  :func:`lifelike.head.fill.fill_skin_box`); the frame's left-over marks touching the mask join
  it, the eyes seen through clear lenses are kept and the lens tests leave their brows alone
  (:mod:`lifelike.head.leftovers`);
* **not skin** (:class:`SkinModel`: a robust Gaussian of the face's skin colour in CIELAB,
  lightness down-weighted so that shading is not taken for a colour change): pixels beyond the
  face oval, and above the nose in the upper face away from the eyes, brows and lips, that are
  far from it are left out of the bake's photo layers (``exclude``); the bake then fills them on
  the surface from the skin around them;
* **scalp** (:func:`hair_colour`, :func:`scalp_weights`): where the photo shows hair just above
  the forehead its median colour paints a cap over the template's scalp (from the hairline back
  to the nape, above the ears); where it shows skin (a bald head) the scalp stays skin.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import binary_fill_holes

from lifelike.face.regions import grow_mask as _within
from lifelike.head.brows import keep_brows
from lifelike.head.fill import fill_skin_box, inpaint_box, surface_shading
from lifelike.head.leftovers import eye_guard, leftover_patches

__all__ = ["CleanTexture", "SkinModel", "clean_texture", "glasses_mask", "hair_colour", "hair_cap_shading", "scalp_weights"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CleanTexture:
    """What the bake reads instead of the raw photo.

    Attributes
    ----------
    photo, albedo : (h, w, 3) float32
        The photo and the de-lit albedo with the glasses inpainted.
    exclude : (h, w) bool
        Pixels whose colour is not the skin's (background, stray hair): not read by the bake.
    glasses : (h, w) bool or None
        The glasses pixels that were inpainted with skin (None: no glasses found).
    brows : (h, w) bool or None
        The glasses' mask pixels inside the brows kept as the photo shows them or refilled with the
        brow's own pixels, not with skin (:func:`lifelike.head.brows.keep_brows`; None: none).
    hair : (3,) float32 or None
        The photo's hair colour above the forehead (None: the scalp shows skin, a bald head).
    hair_albedo : (3,) float32 or None
        The same pixels' de-lit albedo.
    """

    photo: np.ndarray
    albedo: np.ndarray
    exclude: np.ndarray
    glasses: np.ndarray | None
    hair: np.ndarray | None
    hair_albedo: np.ndarray | None
    brows: np.ndarray | None = None


@dataclass(frozen=True)
class SkinModel:
    """A Gaussian of skin colour in CIELAB (``L`` scaled by ``lightness_weight``)."""

    mean: np.ndarray
    inverse: np.ndarray
    lightness_weight: float = 0.35

    @classmethod
    def fit(cls, photo: np.ndarray, where: np.ndarray, lightness_weight: float = 0.35) -> "SkinModel | None":
        """Fit on the pixels ``where`` selects; the 80 % nearest the first fit's mean are refitted
        (hair, shadows and highlights inside the skin mask do not widen it). None with < 50 pixels."""
        if where.sum() < 50:
            return None
        lab = _lab(photo[where], lightness_weight)
        model = cls._from(lab, lightness_weight)
        d = model.distance_lab(lab)
        return cls._from(lab[d <= np.percentile(d, 80)], lightness_weight)

    @classmethod
    def _from(cls, lab: np.ndarray, lightness_weight: float) -> "SkinModel":
        lab = lab.astype(np.float64)
        mean = np.median(lab, axis=0)
        d = lab - lab.mean(axis=0)
        # einsum, not np.cov: a BLAS product's sum order follows its thread count, and a pixel near
        # the threshold must fall on the same side in every worker (same photo, same bytes)
        cov = np.einsum("ni,nj->ij", d, d) / max(len(d) - 1, 1) + np.eye(3)  # the floor: flat synthetic skin
        return cls(np.round(mean, 6), np.round(np.linalg.inv(cov), 9), lightness_weight)

    def distance_lab(self, lab: np.ndarray) -> np.ndarray:
        d = lab - self.mean
        return np.round(np.sqrt(np.einsum("...i,ij,...j->...", d, self.inverse, d)), 6)

    def distance(self, pixels: np.ndarray) -> np.ndarray:
        """Mahalanobis distance of RGB ``pixels (..., 3)`` in [0, 1] to the skin colour."""
        return self.distance_lab(_lab(pixels, self.lightness_weight))


def _lab(rgb: np.ndarray, lightness_weight: float) -> np.ndarray:
    """CIELAB of RGB in [0, 1], float64, rounded to 1e-3 (a last-bit difference between machines
    or workers must not move a pixel across the not-skin threshold)."""
    shape = rgb.shape
    lab = cv2.cvtColor(np.clip(rgb.reshape(-1, 1, 3), 0, 1).astype(np.float32), cv2.COLOR_RGB2LAB).reshape(shape)
    lab = np.round(lab.astype(np.float64), 3)
    lab[..., 0] *= lightness_weight
    return lab


def glasses_mask(character) -> np.ndarray | None:
    """(h, w) bool glasses pixels of the character's photo (frames and dark lenses), or None.

    The frames come from the one glasses detector (:func:`lifelike.face.glasses.detect_glasses`),
    reused from the hair stage's zones when it ran. Dark lenses (sunglasses): the dark pixels connected to the eyes
    (:func:`_dark_lenses`); mirrored or tinted ones: the not-skin pixels connected to them when
    the skin round the eyes does not show through (:func:`_opaque_lenses`).
    """
    found = _glasses(character)
    return None if found is None else found[0]


def _glasses(character) -> tuple[np.ndarray, bool] | None:
    """:func:`glasses_mask` and whether the detector calls its lenses tinted (they hide the eyes:
    dark, mirrored), or None."""
    from lifelike.face.glasses import detect_glasses

    hair = getattr(character, "hair", None)
    zones = getattr(hair, "zones", None)
    if zones is not None and not zones.has_glasses:
        return None
    # the hair stage's detector answer when it ran (the detector costs ~0.2 s at 1 MP)
    found = getattr(zones, "found_glasses", None) or detect_glasses(character.photo.pixels, character.landmarks)
    frames, present = (zones.glasses, zones.has_glasses) if zones is not None else (found.mask, found.present)
    if not present or not frames.any():
        return None
    photo, masks, landmarks = character.photo.pixels, character.masks, character.landmarks
    lenses = _dark_lenses(photo, frames, masks, landmarks) | _opaque_lenses(photo, frames, masks, landmarks)
    if not found.tinted:  # clear lenses: the brows above them are seen (the dark-lens test's hysteresis reaches them)
        lenses &= ~masks.brows
    return frames | lenses, bool(found.tinted)


def _dark_lenses(photo: np.ndarray, frames: np.ndarray, masks, landmarks, core: float = 0.5,
                 grown: float = 0.75, reach: float = 1.5) -> np.ndarray:
    """(h, w) bool: sunglasses lenses: where the eyes are mostly darker than ``core`` times the
    skin's median value, the pixels darker than ``grown`` times it that connect to the eyes
    within ``reach`` eye widths of them (an aviator's lens reaches 1.2 eye widths above the eye) (a hysteresis: a gradient lens, dark at the top and light at the
    bottom, is one lens), with the frames, holes filled. Nothing for
    clear lenses, which show the eye's own colours."""
    out = np.zeros(frames.shape, bool)
    value = photo.max(axis=2)
    skin = masks.face & ~frames
    if not skin.any() or not masks.eyes.any():
        return out
    median = float(np.median(value[skin]))
    dark = value < core * median
    if dark[masks.eyes].mean() < 0.6:
        return out
    near = _within(masks.eyes, int(round(reach * _eye_width(landmarks))))
    weak = value < grown * median
    count, labels = cv2.connectedComponents((weak & near).astype(np.uint8))
    touching = np.unique(labels[masks.eyes & weak])
    lens = np.isin(labels, touching[touching > 0])
    return binary_fill_holes(lens | (frames & near)) | masks.eyes


def _eye_width(landmarks) -> float:
    p = landmarks.points[:, :2]
    return 0.5 * float(np.linalg.norm(p[33] - p[133]) + np.linalg.norm(p[263] - p[362]))


def _opaque_lenses(photo: np.ndarray, frames: np.ndarray, masks, landmarks, threshold: float = 4.0) -> np.ndarray:
    """(h, w) bool: lenses one cannot see the skin through (mirrored, tinted): when most of the
    ring round the eyes (half an eye width: lids and the skin under the eyes, through a clear lens)
    is not skin (:class:`SkinModel` of the face away from the eyes), the not-skin pixels connected
    to the eyes within an eye width (with the frames, holes filled) and the eyes."""
    out = np.zeros(frames.shape, bool)
    width = _eye_width(landmarks)
    near = _within(masks.eyes, int(round(width)))
    model = SkinModel.fit(photo, masks.face & ~near & ~masks.brows & ~frames & ~masks.lips & ~masks.mouth)
    if model is None or not masks.eyes.any():
        return out
    ring = _within(masks.eyes, int(round(0.5 * width))) & ~masks.eyes & ~masks.brows & ~frames
    ys, xs = np.nonzero(near)
    not_skin = np.zeros(frames.shape, bool)
    not_skin[ys, xs] = model.distance(photo[ys, xs]) > threshold
    if not ring.any() or not_skin[ring].mean() < 0.5:
        return out
    count, labels = cv2.connectedComponents((not_skin & near).astype(np.uint8))
    touching = np.unique(labels[masks.eyes & not_skin])
    lens = np.isin(labels, touching[touching > 0])
    return binary_fill_holes(lens | (frames & near)) | masks.eyes


def _kept_eyes(masks, face: float, guard: np.ndarray | None) -> np.ndarray:
    """(h, w) bool the frame searches never take: ``guard`` (``eye_guard``), else the eyes grown 1 %."""
    return _within(masks.eyes, int(round(0.01 * face))) if guard is None else guard


def _frame_remains(photo: np.ndarray, glasses: np.ndarray, model: SkinModel, masks, face: float, threshold: float,
                   reach: float = 0.05, guard: np.ndarray | None = None) -> np.ndarray:
    """(h, w) bool: the frame pixels the detector's mask missed: inside the face oval, within
    ``reach`` of the face size of the glasses mask, not skin (:class:`SkinModel`), connected to
    the mask, and neither ``guard`` (None: the eyes grown by 1 % of the face: the lashes) nor the brows. The
    detector's frames leave a lens's outer rim, the bridge or the temples' start; inpainted
    around, they stayed as lines across the head's eyes."""
    near = _within(glasses, int(round(reach * face))) & binary_fill_holes(masks.face)
    near &= ~_kept_eyes(masks, face, guard) & ~masks.brows
    ys, xs = np.nonzero(near & ~glasses)
    far = np.zeros(glasses.shape, bool)
    far[ys, xs] = model.distance(photo[ys, xs]) > threshold
    count, labels = cv2.connectedComponents((far | glasses).astype(np.uint8))
    touching = np.unique(labels[glasses])
    return far & np.isin(labels, touching[touching > 0])


def _frame_ridges(photo: np.ndarray, glasses: np.ndarray, masks, landmarks, reach: float = 0.06,
                  width: float = 0.025, contrast: float = 0.08, min_length: float = 0.04,
                  thickness: float = 0.05, alone: float = 0.1, guard: np.ndarray | None = None) -> np.ndarray:
    """(h, w) bool: thin frame pieces of any colour the detector's mask and the colour search
    missed (a wire rim's arc under a lens, a light-brown rim close to the skin's colour): the
    ridges of the luminance (morphological black-hat and top-hat over ``width`` of the face size,
    stronger than ``contrast``) in the lenses' reach (within ``reach`` of the glasses mask or an
    eye width of the eyes, where a lens's rim runs), inside the face oval and away from ``guard``
    (None: the eyes grown by 1 % of the face: the lashes) and the brows, kept as pieces no thicker on average
    (their area over the extent of their box) than ``thickness`` of the face size and at least
    ``min_length`` of it long when they touch the mask grown by 1 % of the face, ``alone`` when
    they do not (a lower rim's arc the detector's mask does not reach). A rim follows the lens
    outline on for its whole length; skin's pores and short creases are shorter, and a net of
    wrinkles or a hair's edge is thicker.""" 
    face = landmarks.face_size
    lenses = _within(glasses, int(round(reach * face))) | _within(masks.eyes, int(round(_eye_width(landmarks))))
    near = lenses & binary_fill_holes(masks.face)
    near &= ~_kept_eyes(masks, face, guard) & ~masks.brows & ~glasses
    ys, xs = np.nonzero(near)
    if len(ys) == 0:
        return np.zeros(glasses.shape, bool)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    grey = np.ascontiguousarray(photo[y0:y1, x0:x1].mean(axis=2), np.float32)
    size = 2 * max(int(round(0.5 * width * face)), 1) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    ridge = np.maximum(cv2.morphologyEx(grey, cv2.MORPH_BLACKHAT, kernel),
                       cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, kernel)) > contrast
    ridge &= near[y0:y1, x0:x1]
    touch = _within(glasses, int(round(0.01 * face)) + 1)[y0:y1, x0:x1]
    count, labels, stats, _ = cv2.connectedComponentsWithStats(ridge.astype(np.uint8), connectivity=8)
    extent = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
    touching = np.zeros(count, bool)
    touching[np.unique(labels[touch & ridge])] = True
    area = stats[:, cv2.CC_STAT_AREA]
    keep = (area <= thickness * face * extent) & (extent >= np.where(touching, min_length, alone) * face)
    keep[0] = False
    out = np.zeros(glasses.shape, bool)
    out[y0:y1, x0:x1] = keep[labels]
    return out


def _leftovers(photo, glasses, model: SkinModel, masks, landmarks, threshold: float, guard, hair) -> np.ndarray:
    """(h, w) bool: :func:`lifelike.head.leftovers.leftover_patches` of the glasses within 4 % of the
    face size of the face oval, away from :func:`_kept_eyes`, the brows and ``hair``, above the nose
    tip; the skin they are measured against passes both the shading-tolerant ``model`` and the test
    with the full lightness (a brown strand passes the first)."""
    face = landmarks.face_size
    near = _within(glasses, int(round(0.06 * face))) & ~glasses
    ys, xs = np.nonzero(near)
    skin = np.zeros(glasses.shape, bool)
    lit = SkinModel.fit(photo, near & masks.face & ~_within(masks.eyes | masks.brows, int(round(0.01 * face))),
                        lightness_weight=1.0)  # the skin round the glasses: fewer pixels to fit than the face's
    ok = model.distance(photo[ys, xs]) <= threshold
    if lit is not None:
        ok &= lit.distance(photo[ys, xs]) <= threshold
    skin[ys, xs] = ok
    # the frame's outer corners run past the landmark oval at the temples (the bake reads 8 % beyond it)
    allowed = _within(binary_fill_holes(masks.face), int(round(0.04 * face))) & ~masks.brows
    allowed &= ~_below_nose(landmarks, glasses.shape)  # nostrils, the upper lip's stubble: not glasses
    allowed &= ~_kept_eyes(masks, face, guard)
    if hair is not None:
        allowed &= ~hair
    lightness = cv2.cvtColor(np.clip(photo, 0, 1).astype(np.float32), cv2.COLOR_RGB2LAB)[..., 0]
    brows = masks.brows & ~_kept_eyes(masks, face, guard)
    if hair is not None:  # (~False is -1, an integer mask)
        brows &= ~hair
    return leftover_patches(lightness, glasses, skin & allowed, allowed, face, light_only=brows)


def _fill_glasses(photo, albedo, grown, model: SkinModel, masks, face: float, threshold: float, foreign, hair,
                  shade=None):
    """Photo and albedo with ``grown`` filled by :func:`lifelike.head.fill.fill_skin_box` from the skin
    within 5 % of the face size around it: skin-coloured pixels (``model``), neither ``foreign``,
    ``hair`` (the hair stage's strands, None: none) nor the eyes and brows grown by 1 % of the face size;
    the photo's colour follows ``shade`` (the lighting's shading, a callable of the box; the albedo
    is de-lit already)."""
    pad = int(round(0.05 * face))
    near = _within(grown, pad) & ~grown
    features = _within(masks.eyes | masks.brows, int(round(0.01 * face)))
    for other in (foreign, hair):
        if other is not None:
            near &= ~other
    near &= ~features
    ys, xs = np.nonzero(near)
    skin = np.zeros(grown.shape, np.float32)
    colours = photo[ys, xs]
    # weighted by the distance to the skin's colour with its full lightness: a strand's dark brown
    # passes the shading-tolerant test but must not darken the fill
    lit = SkinModel.fit(photo, masks.face & ~grown & ~features, lightness_weight=1.0)
    weight = np.exp(-0.5 * (lit.distance(colours) / 4.0) ** 2) if lit is not None else 1.0
    skin[ys, xs] = np.where(model.distance(colours) <= threshold, weight, 0.0)
    return tuple(fill_skin_box([photo, albedo], grown, skin, pad, grain_sigma=0.012 * face,
                               band=max(0.04 * face, 4.0), ramp=max(0.008 * face, 2.0), shades=[shade, None]))


def clean_texture(character, *, threshold: float = 4.0) -> CleanTexture:
    """The photo and albedo the head's bake reads (module docstring).

    Parameters
    ----------
    character : lifelike.pipeline.Character
    threshold : float
        Mahalanobis distance to the skin colour beyond which a pixel is not skin.
    """
    photo, albedo = character.photo.pixels, character.lighting.albedo
    masks, landmarks = character.masks, character.landmarks
    h, w = photo.shape[:2]
    if masks is None:  # a bare character (no face masks): nothing to clean
        return CleanTexture(photo, albedo, np.zeros((h, w), bool), None, None, None)
    face = landmarks.face_size
    features = _within(masks.eyes | masks.brows | masks.lips | masks.mouth, int(round(0.03 * face)))
    hair_map = None
    if getattr(character, "hair", None) is not None:
        hair_map = character.hair.hair_mask((h, w))
    found = _glasses(character)
    glasses, opaque = (None, False) if found is None else found
    brow_fill = None
    not_skin_source = features | (glasses if glasses is not None else False)
    if hair_map is not None:
        not_skin_source = not_skin_source | hair_map
    model = SkinModel.fit(photo, masks.face & ~not_skin_source)
    if glasses is not None:
        # through clear lenses the eyes are seen: kept, and the frame searched up to the lashes (the
        # dark and the opaque lenses' masks hold the eyes whole)
        guard = None if opaque else eye_guard(masks, landmarks)
        if model is not None:
            glasses = glasses | _frame_remains(photo, glasses, model, masks, face, threshold, guard=guard)
            glasses = glasses | _frame_ridges(photo, glasses, masks, landmarks, guard=guard)
            glasses = glasses | _leftovers(photo, glasses, model, masks, landmarks, threshold, guard, hair_map)
        grown = _within(glasses, int(round(0.008 * face)) + 1)
        if guard is not None:
            grown &= ~guard
        if model is not None:
            foreign = _beyond_face(photo, _within(glasses, int(round(0.1 * face))), masks, model, threshold)
            shade = surface_shading(character.coarse_surface or character.surface, character.lighting.coefficients)
            if not opaque:  # a dark or mirrored lens over a brow hides it: the skin's fill takes it
                photo, albedo, brow_fill = keep_brows(photo, albedo, grown, masks.brows, model, face)
                grown &= ~brow_fill
            photo, albedo = _fill_glasses(photo, albedo, grown, model, masks, face, threshold, foreign, hair_map, shade)
        else:
            radius = max(int(round(0.005 * face)), 3)
            photo, albedo = inpaint_box(photo, grown, radius), inpaint_box(albedo, grown, radius)
        glasses = grown
    exclude = np.zeros((h, w), bool)
    hair = hair_albedo = None
    if model is not None:
        oval = binary_fill_holes(masks.face)
        # beyond the face oval (hair, background) and in the upper face away from the features
        # (hair over the forehead); the lower face keeps its colours (stubble, a beard's shadow)
        lower = _below_nose(landmarks, (h, w))
        candidates = ~oval | (oval & ~features & ~lower)
        ys, xs = np.nonzero(_within(oval, int(round(0.08 * face))) & candidates)
        far = model.distance(photo[ys, xs]) > threshold
        exclude[ys[far], xs[far]] = True
        hair, hair_albedo = hair_colour(photo, albedo, landmarks, model, threshold)
    logger.info("head texture: %s glasses px inpainted, %d px not skin left out, scalp %s",
                0 if glasses is None else int(glasses.sum()), int(exclude.sum()),
                "bald" if hair is None else "hair " + ", ".join(f"{c:.2f}" for c in hair))
    return CleanTexture(photo, albedo, exclude, glasses, hair, hair_albedo, brow_fill)


def _beyond_face(photo: np.ndarray, near: np.ndarray, masks, model: SkinModel, threshold: float) -> np.ndarray:
    """(h, w) bool: the not-skin pixels beyond the face oval and ``near`` (the wall, a railing,
    hair round the glasses): no source for the glasses' fill."""
    out = near & ~binary_fill_holes(masks.face)
    ys, xs = np.nonzero(out)
    out[ys, xs] = model.distance(photo[ys, xs]) > threshold
    return out


def _below_nose(landmarks, shape) -> np.ndarray:
    """(h, w) bool: the image side of the line through the nose tip (across the face) that holds the chin."""
    p = landmarks.points[:, :2]
    tip, chin, top = p[1], p[152], p[10]
    down = chin - top
    down /= max(np.linalg.norm(down), 1e-9)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return (xx - tip[0]) * down[0] + (yy - tip[1]) * down[1] > 0


def hair_colour(photo: np.ndarray, albedo: np.ndarray, landmarks, model: SkinModel, threshold: float = 4.0,
                min_fraction: float = 0.35) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The photo's and the albedo's median colour of the hair just above the forehead, or None, None.

    Samples a band from 5 % to 25 % of the face size above the top of the face oval (landmark 10),
    a third of the face size wide, along the face's up direction. Hair when at least
    ``min_fraction`` of the band's pixels inside the photo are neither skin nor like the photo's
    background (:func:`_like_background`); a bald head (or a forehead that runs on, or hair cut
    so short that the band sees the wall behind) is skin there.
    """
    p = landmarks.points[:, :2]
    top, chin = p[10], p[152]
    up = top - chin
    up /= max(np.linalg.norm(up), 1e-9)
    across = np.array([-up[1], up[0]])
    face = landmarks.face_size
    t, s = np.meshgrid(np.linspace(0.05, 0.25, 17) * face, np.linspace(-0.17, 0.17, 25) * face)
    xy = top + t.reshape(-1, 1) * up + s.reshape(-1, 1) * across
    h, w = photo.shape[:2]
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
    if inside.sum() < 0.3 * len(xy):
        return None, None
    ij = np.rint(xy[inside]).astype(np.int64)
    colours = photo[ij[:, 1], ij[:, 0]]
    # not skin and not the background (the photo's border above the face: a short crop of hair
    # in front of a white wall is not white hair)
    far = (model.distance(colours) > threshold) & ~_like_background(photo, colours)
    if far.mean() < min_fraction:
        return None, None
    hair = np.median(colours[far], axis=0).astype(np.float32)
    hair_albedo = np.median(albedo[ij[far, 1], ij[far, 0]], axis=0).astype(np.float32)
    return hair, hair_albedo


def _like_background(photo: np.ndarray, colours: np.ndarray, delta_e: float = 12.0) -> np.ndarray:
    """(k,) bool: ``colours`` within ``delta_e`` (CIELAB) of the median colour of the photo's top
    border (its top 3 % of rows, and the side 3 % of columns down to a quarter of the height)."""
    h, w = photo.shape[:2]
    r, c = max(h // 33, 1), max(w // 33, 1)
    border = np.concatenate([photo[:r].reshape(-1, 3), photo[:h // 4, :c].reshape(-1, 3),
                             photo[:h // 4, -c:].reshape(-1, 3)])
    background = _lab(np.median(border, axis=0)[None].astype(np.float32), 1.0)[0]
    return np.linalg.norm(_lab(colours.astype(np.float32), 1.0) - background, axis=-1) < delta_e


def scalp_weights(template, vertices_yup: np.ndarray, feather: float = 0.012) -> np.ndarray:
    """(n,) in [0, 1]: how much of a hair cap each template vertex (Y up, metres) lies under.

    The hairline follows the usual proportions of a head: at the front one brow-to-nose-base
    height above the brows (the facial thirds), falling toward the nape with the angle ``a`` round
    the head's vertical axis as ``((1 - cos a) / 2) ** 3`` (at the sides it stays above the ears),
    down to a third of the way from the nose base to the chin at the back. ``feather`` metres of
    smooth ramp across it.
    """
    lm = template.landmarks
    brow = lm[17:27, 1].mean()
    nose = lm[33, 1]
    chin = lm[8, 1]
    front = brow + (brow - nose)
    nape = nose - (nose - chin) / 3
    skin = template.mesh.vertices[template.part == 0]
    centre = 0.5 * (skin.min(axis=0) + skin.max(axis=0))[[0, 2]]  # the box's: the face's many vertices pull a mean forward
    angle = np.arctan2(vertices_yup[:, 0] - centre[0], vertices_yup[:, 2] - centre[1])
    line = front - (front - nape) * ((1 - np.cos(angle)) / 2) ** 3
    x = np.clip((vertices_yup[:, 1] - line) / feather + 0.5, 0, 1)
    return x * x * (3 - 2 * x)


#: Strands per radian round the head (incommensurate, so the streaks do not repeat) and their
#: slow drift with the height (radians per metre): combed-back hair seen as fine streaks.
_STREAKS = ((97.0, 31.0), (151.0, -47.0), (233.0, 73.0), (389.0, -113.0))


def hair_cap_shading(points_yup: np.ndarray, template, streaks: float = 0.12, gradient: float = 0.1) -> np.ndarray:
    """(k,) lightness factors of the hair cap at ``points_yup`` (template space: Y up, metres).

    A one-colour cap reads as a painted helmet: hair shows fine streaks along its strands and is
    lit from above. The strands are taken to run from the hairline over the crown (along the
    head's meridians), so the streaks vary with the angle round the vertical axis and slowly with
    the height: ``1 + streaks * mean_i sin(k_i a + m_i y + phi_i)`` (fixed, incommensurate
    frequencies: the same for every head), times a top-to-nape ramp of ``+-gradient``. Procedural,
    not read from the photo (the photo shows the hair from the front only). Median about 1, so the
    cap keeps the photo's median hair colour.
    """
    p = np.asarray(points_yup, np.float64)
    skin = template.mesh.vertices[template.part == 0]
    lo, hi = skin.min(axis=0), skin.max(axis=0)
    centre = 0.5 * (lo + hi)
    angle = np.arctan2(p[:, 0] - centre[0], p[:, 2] - centre[2])
    wave = np.mean([np.sin(k * angle + m * p[:, 1] + 1.7 * i) for i, (k, m) in enumerate(_STREAKS)], axis=0)
    nape = template.landmarks[33, 1]  # the nose base's height: where the cap ends at the back
    height = np.clip((p[:, 1] - nape) / max(hi[1] - nape, 1e-9), 0.0, 1.0)
    return (1.0 + streaks * wave) * (1.0 + gradient * (2.0 * height - 1.0))
