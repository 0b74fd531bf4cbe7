"""The hair stage, Algorithm 2: photo -> M, O, H -> traces -> groups -> fitted strands -> realism."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from lifelike.face.landmarks import NOSE_TOP
from lifelike.types import FaceMasks, Landmarks, Mesh, Photo, PixelSurface, Strands

from .attach import SurfaceSampler, mesh_attachment
from .colour import strand_colours
from .facial import FACIAL_REGIONS, FacialHair, facial_hair_regions, skin_reference
from .fitting import StrandParameters, cluster_hairs, fit_groups
from .lashes import agrees_with_template, assign_lids, eyelid_splines, fit_lashes, lash_rows
from .orientation import WAVELENGTHS, OrientationMaps, orientation_maps
from .realism import StrandSet, densify, projection_mask, remove_wrinkle_blobs, vary
from .solver import resample_arclength
from .strand_model import SEGMENTS, growth_direction, taper_widths
from .tracing import orient_from_landmark, trace_hairs
from .zones import BEARD, EYEBROW, EYELASH, MOUSTACHE, REGIONS, UPPER_REGIONS, HairZones, hair_zones, region_anchor

__all__ = ["HairOptions", "HairResult", "Detection", "detect_hairs", "grow_hair", "strands_from_set"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HairOptions:
    """Hyper-parameters of the hair stage (defaults: the thesis's, where it gives them).

    Attributes
    ----------
    threshold, threshold_factor : float
        ``tau`` of Eq. (3.4) is ``max(threshold, threshold_factor * median M on bare skin)``
        (the face minus every hair zone), V/S contrast units.
    wavelengths : tuple of float
        Gabor wavelengths at ``reference_face_px`` (section 3.4.1).
    orientations : int
        Gabor directions over 180 degrees.
    reference_face_px : float
        Face size (landmark box diagonal, px) at which the wavelengths apply; larger faces are
        analysed at ``reference_face_px / face`` scale (= wavelengths scaled with the face).
    ridge_ratio : float
        See :func:`lifelike.hair.orientation.orientation_maps`.
    max_turn_deg, join_gap_px : float
        Eq. (3.5)'s 10 degrees and the 3 px re-joining distance (working pixels).
    min_trace_px : int
        Shorter traces are noise.
    beard_groups, eyebrow_groups, eyelash_groups : int
        k-means groups: 70 beard+moustache, 10 per eyebrow, 4 eyelid lines (94 in all).
    elevation_deg : tuple of 4 floats
        Growth angle above the skin per region (beard, moustache, eyebrow, eyelash); eyebrows grow
        along the tangent (section 3.6.5).
    densify : bool
        Section 3.7.1.
    length_jitter, rotation_jitter_deg : float
        Eq. (3.16)'s ``lambda_l`` (relative) and ``lambda_r`` (degrees per axis).
    n_jobs : int
        joblib workers over groups (results do not depend on it).
    detect_glasses : bool
    width_px : float
        Root width ``w`` of a strand in working pixels (H is thinned to centre lines, so the
        width is not measured: at the reference face size a facial hair is about one pixel).
    lash_min_angle_deg : float
        Eyelash traces closer than this to the eyelid's direction are the lid's edge (dropped).
    lash_max_turn_deg : float
        Fitted lashes farther than this from the lash template's direction at their root are
        creases or frame edges (dropped).
    lash_slide : float
        How far (fraction of the lid) a detected lash's root may slide along the lid spline in
        the fit (section 3.6.5).
    lash_rows : bool
        Grow a full lash row on every lid from the lash template (:func:`lifelike.hair.lashes.lash_rows`),
        oriented and sized from the detected lashes where there are any.
    lash_min_evidence : float
        The rows grow only on the lids that show lashes: at least this share of the lid's part of
        the lash ring (its pixels nearest to that lid) must read as hair (real photos at 0.5-1 MP:
        0.08-0.25 over the whole ring, even where no single lash can be traced; a bare synthetic
        face: 0.001), so a hairless face stays hairless.
    lash_count, lash_length, lash_curl : (2,) float
        (upper, lower) lid: lashes per lid, template length in eye widths, curl ``g`` (negative:
        toward the top of the photo).
    lash_segments : int
        Segments of an eyelash strand in the output (lashes have no coil: fewer points suffice).
    max_trace_fraction : float
        Traces longer than this fraction of the face size are edges, not hairs.
    isolation_radius, min_neighbours : float, int
        A trace needs ``min_neighbours`` other traces within ``isolation_radius`` face sizes.
    facial_regions : bool
        Decide per lower-face region whether it has hair before tracing
        (:func:`lifelike.hair.facial.facial_hair_regions`); off, every beard-zone hair is traced.
    beard_added_fraction : float
        Where a beard's hairs could not be traced over much of its area, densification fills that
        area and may add up to this many strands per fitted one (few traces, a large area).
    """

    threshold: float = 0.015
    threshold_factor: float = 2.5
    wavelengths: tuple = WAVELENGTHS
    orientations: int = 18
    reference_face_px: float = 700.0
    ridge_ratio: float = 0.9
    max_turn_deg: float = 10.0
    join_gap_px: float = 3.0
    min_trace_px: int = 5
    beard_groups: int = 70
    eyebrow_groups: int = 10
    eyelash_groups: int = 4
    elevation_deg: tuple = (20.0, 15.0, 0.0, 50.0)
    densify: bool = True
    length_jitter: float = 0.05
    rotation_jitter_deg: float = 1.0
    n_jobs: int = 1
    detect_glasses: bool = True
    width_px: float = 1.0
    lash_min_angle_deg: float = 35.0
    lash_max_turn_deg: float = 45.0
    lash_slide: float = 0.2
    lash_rows: bool = True
    lash_min_evidence: float = 0.02
    lash_count: tuple = (120, 60)
    lash_length: tuple = (0.30, 0.12)
    lash_curl: tuple = (-0.6, 0.3)
    lash_segments: int = 10
    max_trace_fraction: float = 0.12
    isolation_radius: float = 0.04
    min_neighbours: int = 2
    facial_regions: bool = True
    beard_added_fraction: float = 3.0


@dataclass(frozen=True)
class HairResult:
    """What the hair stage found (Tables 3.2/3.3 count its hairs).

    Attributes
    ----------
    strands : Strands
        USD layout, image space.
    strand_set : StrandSet
        The same strands by their parameters (Eq. 3.7), for re-posing (Eq. 5.1).
    maps : OrientationMaps
        ``M``, ``O``, ``H`` at the working resolution.
    zones : HairZones
    traces : tuple of (n_i, 2) float64
        Traced hairs root first, photo pixels.
    trace_region, trace_group : (T,) int64
        Region and k-means group of each trace (-1: dropped, e.g. root off the face).
    counts : dict
        ``{"up": n, "up_added": n, "low": n, "low_added": n, "<region>": n, "<region>_added": n}``.
    seconds : dict
        Wall time per step.
    facial_hair : FacialHair or None
        Hair per lower-face region, with the strands rooted in each.
    """

    strands: Strands
    strand_set: StrandSet
    maps: OrientationMaps
    zones: HairZones
    traces: tuple
    trace_region: np.ndarray
    trace_group: np.ndarray
    counts: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    facial_hair: FacialHair | None = None

    def hair_mask(self, shape: tuple[int, int]) -> np.ndarray:
        """``H`` at the photo's resolution, ``(h, w) bool``."""
        return self.maps.full_resolution(self.maps.hair, shape)

    def summary(self) -> dict:
        """JSON-ready counts and timings for ``result.json``."""
        return {"hairs_up": f"{self.counts['up']}({self.counts['up_added']})",
                "hairs_low": f"{self.counts['low']}({self.counts['low_added']})",
                "counts": dict(self.counts), "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
                "glasses": bool(self.zones.has_glasses), "working_scale": float(self.maps.scale),
                "facial_hair": None if self.facial_hair is None else self.facial_hair.summary()}

    @property
    def glasses(self):
        """:class:`lifelike.face.glasses.Glasses` found on the face (None when not looked for)."""
        return self.zones.found_glasses


def _groups(region: np.ndarray, obs: np.ndarray, landmarks: Landmarks, options: HairOptions,
            face: float, rng: np.random.Generator) -> np.ndarray:
    pts = landmarks.points[:, :2]
    group = np.full(region.size, -1, np.int64)
    nxt = 0
    root, tip = obs[:, 0], obs[:, -1]
    chord = tip - root
    ang = np.arctan2(chord[:, 1], chord[:, 0])
    length = np.linalg.norm(chord, axis=1)
    feats = np.column_stack([root / face * 4.0, np.cos(2 * ang), np.sin(2 * ang), length / face * 8.0])
    side = np.sign(root[:, 0] - pts[NOSE_TOP][0])

    def assign(sel, k):
        nonlocal nxt
        if sel.any():
            lab = cluster_hairs(feats[sel], k, rng)
            group[sel] = lab + nxt
            nxt += int(lab.max()) + 1

    assign((region == BEARD) | (region == MOUSTACHE), options.beard_groups)
    for sgn in (-1, 1):
        assign((region == EYEBROW) & (side == sgn), options.eyebrow_groups)
    return group


def strands_from_set(strand_set: StrandSet, mesh: Mesh | None = None, segments: int = SEGMENTS,
                     lash_segments: int | None = None) -> Strands:
    """Lay a :class:`StrandSet` out as :class:`lifelike.types.Strands` (USD ``BasisCurves``).

    ``lash_segments`` (optional) gives eyelash strands their own segment count.
    """
    s = strand_set.n_strands
    seg = np.full(s, segments, np.int64)
    if lash_segments is not None:
        seg[strand_set.region == EYELASH] = lash_segments
    start = np.concatenate([[0], np.cumsum(seg + 1)[:-1]]).astype(np.int64)
    pts = np.zeros((int(np.sum(seg + 1)), 3))
    widths = np.zeros(pts.shape[0])
    for n in np.unique(seg):
        sel = np.nonzero(seg == n)[0]
        part = strand_set.take(sel)
        at = start[sel][:, None] + np.arange(n + 1)
        pts[at] = part.points(int(n))
        widths[at] = taper_widths(part.width, int(n))
    if mesh is not None and s:
        tri, bary = mesh_attachment(mesh, strand_set.roots)
    else:
        tri, bary = np.full(s, -1, np.int64), np.zeros((s, 3))
    return Strands(points=pts, counts=seg + 1, widths=widths,
                   region=strand_set.region.astype(np.int64), root_triangle=tri, root_barycentric=bary)


@dataclass(frozen=True)
class Detection:
    """Hairs found in 2D (section 3.4): zones, ``M, O, H`` and the traces.

    Attributes
    ----------
    zones : HairZones
    maps : OrientationMaps
    hair : (hb, wb) bool
        ``H`` after the wrinkle-blob removal, working resolution.
    traces : tuple of (n_i, 2) float64
        Root first (Eq. 3.6), photo pixels.
    region : (T,) int64
        Zone of each trace (majority of its pixels; -1: none).
    traced_pixels : int
        Skeleton pixels in the traces (working resolution).
    facial_hair : FacialHair or None
        Which lower-face regions have hair (:func:`lifelike.hair.facial.facial_hair_regions`);
        ``zones`` already leaves the others out.
    """

    zones: HairZones
    maps: OrientationMaps
    hair: np.ndarray
    traces: tuple
    region: np.ndarray
    traced_pixels: int
    facial_hair: FacialHair | None = None

    def hair_mask(self, shape: tuple[int, int]) -> np.ndarray:
        """``H`` at the photo's resolution, ``(h, w) bool`` (e.g. the detail stage's ``hair_mask``)."""
        return self.maps.full_resolution(self.hair, shape)


def detect_hairs(pixels: np.ndarray, landmarks: Landmarks, masks: FaceMasks, *, options: HairOptions = HairOptions(),
                 wrinkle_mask: np.ndarray | None = None, lap=None, reuse: Detection | None = None) -> Detection:
    """Zones, orientation maps (Eqs. 3.1-3.4), wrinkle-blob removal (5.3), traces (3.5) and roots (3.6).

    Parameters
    ----------
    pixels : (h, w, 3) float
    landmarks, masks
    options : HairOptions
    wrinkle_mask : (h, w) bool, optional
    lap : callable, optional
        Called with a step name after each step (timing).
    reuse : Detection, optional
        An earlier detection of the same photo and options: its zones and ``M, O, H`` are kept
        (the Gabor bank is the stage's costliest step), only wrinkle removal and tracing rerun.

    Returns
    -------
    Detection
    """
    lap = lap or (lambda name: None)
    shape = pixels.shape[:2]
    face = landmarks.face_size
    if reuse is not None:
        zones, maps, facial = reuse.zones, reuse.maps, reuse.facial_hair
    else:
        zones = hair_zones(landmarks, masks, pixels=pixels, detect_glasses=options.detect_glasses)
        lap("zones")
        skin = masks.face & ~zones.region & ~zones.glasses
        maps = orientation_maps(pixels, zones.region, face_px=face, threshold=options.threshold,
                                reference=skin, threshold_factor=options.threshold_factor,
                                wavelengths=options.wavelengths, orientations=options.orientations,
                                reference_face_px=options.reference_face_px, ridge_ratio=options.ridge_ratio)
        lap("orientation")
        facial = None
    hair = maps.hair
    if wrinkle_mask is not None:
        hb, wb = hair.shape
        uv = np.stack(np.meshgrid(np.arange(wb), np.arange(hb)), axis=-1).reshape(-1, 2)
        wr = _labels_at(np.asarray(wrinkle_mask, bool), maps, uv).reshape(hb, wb)
        hair = remove_wrinkle_blobs(hair, wr)
        lap("wrinkle_removal")
    work_paths = trace_hairs(hair, maps.orientation, max_turn_deg=options.max_turn_deg,
                             max_gap=options.join_gap_px, min_pixels=options.min_trace_px)
    traced_px = int(sum(p.shape[0] for p in work_paths))
    paths = [maps.to_photo(p) for p in work_paths]
    labels = zones.label
    region = np.array([np.bincount(labels[np.clip(np.round(p[:, 1]).astype(int), 0, shape[0] - 1),
                                          np.clip(np.round(p[:, 0]).astype(int), 0, shape[1] - 1)] + 1,
                                   minlength=len(REGIONS) + 1).argmax() - 1 for p in paths], np.int64)
    mids = np.array([p[p.shape[0] // 2] for p in paths]) if paths else np.zeros((0, 2))
    # Not hairs: traces longer than any facial hair (shading edges, the jaw's silhouette), and lone
    # traces with no other hair nearby (pores, moles and noise on bare skin).
    arc = np.array([np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in paths])
    region[arc > options.max_trace_fraction * face] = -1
    if len(paths) and options.min_neighbours > 0:
        tree = cKDTree(mids)
        near = np.array([len(n) - 1 for n in tree.query_ball_point(mids, options.isolation_radius * face)])
        region[near < options.min_neighbours] = -1
    if reuse is None and options.facial_regions:
        # Which lower-face regions have hair, from H's ridges less those of traces longer than
        # any facial hair (scalp strands over the face, a straw, a scarf's or a collar's edge);
        # no strand grows in the others.
        edges = np.zeros(shape, np.uint8)
        for p in (p for p, a in zip(paths, arc) if a > options.max_trace_fraction * face):
            cv2.polylines(edges, [np.round(p).astype(np.int32)], False, 1, max(1, int(round(2 * maps.scale))))
        traced = maps.full_resolution(hair, shape) & ~edges.astype(bool)
        facial = facial_hair_regions(pixels, landmarks, masks, zones.label, traced.astype(bool),
                                     skin_reference(landmarks, masks, ~zones.region & ~zones.glasses))
        label = zones.label.copy()
        label[np.isin(label, (BEARD, MOUSTACHE)) & ~facial.allowed] = -1
        zones = replace(zones, label=label)
        if len(paths):
            at = np.clip(np.round(mids).astype(int), 0, [shape[1] - 1, shape[0] - 1])
            region[np.isin(region, (BEARD, MOUSTACHE)) & ~facial.allowed[at[:, 1], at[:, 0]]] = -1
    paths = orient_from_landmark(paths, region_anchor(landmarks, region, mids))
    lap("tracing")
    return Detection(zones=zones, maps=maps, hair=hair, traces=tuple(paths), region=region, traced_pixels=traced_px,
                     facial_hair=facial)


def grow_hair(photo: Photo, landmarks: Landmarks, masks: FaceMasks, surface: PixelSurface, mesh: Mesh | None = None,
              *, wrinkle_mask: np.ndarray | None = None, options: HairOptions = HairOptions(),
              rng: np.random.Generator, detection: Detection | None = None) -> HairResult:
    """Detect, trace and grow 3D facial-hair strands from one photo (chapter 3, Algorithm 2).

    Parameters
    ----------
    photo : Photo
    landmarks : Landmarks
    masks : FaceMasks
    surface : PixelSurface
        Depth and normals under the roots.
    mesh : Mesh, optional
        Roots get its triangle and barycentric coordinates (for Eq. (5.1)).
    wrinkle_mask : (h, w) bool, optional
        Wrinkle map: hair blobs lying on a wrinkle are dropped (section 5.3).
    options : HairOptions
    rng : numpy.random.Generator
        k-means seeds, density roots and Eq. (3.16)'s variations.
    detection : Detection, optional
        :func:`detect_hairs` of this photo with the same options, computed earlier (e.g. for the
        detail stage's ``hair_mask``): its Gabor maps are reused (same result, one bank less).

    Returns
    -------
    HairResult
    """
    seconds = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        seconds[name] = now - clock
        clock = now

    shape = (photo.height, photo.width)
    face = landmarks.face_size
    det = detect_hairs(photo.pixels, landmarks, masks, options=options, wrinkle_mask=wrinkle_mask, lap=lap,
                       reuse=detection)
    zones, maps, hair, paths, region = det.zones, det.maps, det.hair, list(det.traces), det.region
    labels = zones.label
    sampler = SurfaceSampler(surface, max_snap=0.12 * face)
    lids = eyelid_splines(landmarks, sampler)
    is_lash = region == EYELASH
    lid = np.zeros(len(paths), np.int64)
    t0 = np.zeros(len(paths))
    lash_ok = ~is_lash
    if is_lash.any():
        lid[is_lash], t0[is_lash], lash_ok[is_lash] = assign_lids(
            lids, [paths[i] for i in np.nonzero(is_lash)[0]], min_angle_deg=options.lash_min_angle_deg)
    roots_xy = np.array([p[0] for p in paths]) if paths else np.zeros((0, 2))
    roots, normals, ok = sampler(roots_xy)
    keep = ok & (region >= 0) & lash_ok
    hairs, lashes = keep & ~is_lash, keep & is_lash
    obs = (resample_arclength(_stack_paths(paths), SEGMENTS + 1) if paths
           else np.zeros((0, SEGMENTS + 1, 2)))
    group = np.full(len(paths), -1, np.int64)
    group[hairs] = _groups(region[hairs], obs[hairs], landmarks, options, face, rng)
    # The 4 eyelash groups are the lid lines (section 3.6).
    group[lashes] = group.max(initial=-1) + 1 + lid[lashes]
    lap("grouping")
    elev = np.deg2rad(np.asarray(options.elevation_deg, float))
    params = fit_groups(obs[hairs], roots[hairs], normals[hairs], elev[region[hairs]], group[hairs],
                        n_jobs=options.n_jobs)
    lash_params, lash_t = fit_lashes(obs[lashes], lids, lid[lashes], t0[lashes], elev[EYELASH],
                                     curl=options.lash_curl, slide=options.lash_slide)
    agree = agrees_with_template(lids, lash_params, lid[lashes], lash_t, max_deg=options.lash_max_turn_deg)
    lash_params = StrandParameters(*(getattr(lash_params, f)[agree] for f in StrandParameters.__dataclass_fields__))
    lash_t = lash_t[agree]
    keep[np.nonzero(lashes)[0][~agree]] = False
    lashes &= keep
    group[~keep] = -1
    for i, root in zip(np.nonzero(lashes)[0], lash_params.roots):
        paths[i] = np.vstack([root[:2], paths[i]])  # the trace from the root found on the lid
    width = options.width_px * maps.scale
    fitted = StrandSet.concatenate([_strand_set(params, region[hairs], width),
                                    _strand_set(lash_params, np.full(lash_t.size, EYELASH), width)])
    lap("fitting")
    grown = fitted
    if options.densify and fitted.n_strands >= 3:
        def attach(uv):
            return sampler(maps.to_photo(uv))

        def region_at(uv):
            lab = _labels_at(labels, maps, uv).astype(np.int64)
            # Lid edges fill the lash ring's H: lashes are never densified.
            return np.where(lab == EYELASH, -1, lab)

        thick = max(1, int(round(width / maps.scale)))
        target, budget = hair, 1.0
        if det.facial_hair is not None and det.facial_hair.present:
            # Section 3.6: where a beard's hairs do not separate, its area (the region's pixels
            # that differ from the skin, and the ridges' neighbourhood) asks for strands too.
            area = _beard_area(hair, det.facial_hair, maps, fitted, face)
            if area is not None:
                target, budget = area, options.beard_added_fraction
        grown = densify(fitted, target, maps.to_work, attach, region_at, rng, thickness=thick,
                        max_added_fraction=budget)
    shown = _lids_showing_lashes(hair, labels, maps, lids, options.lash_min_evidence) if options.lash_rows else None
    if shown is not None and shown.any():
        rows = lash_rows(replace(lids, valid=lids.valid & shown), rng, elevation=float(elev[EYELASH]), width=width, counts=options.lash_count,
                         length=options.lash_length, curl=options.lash_curl, fitted=lash_params,
                         fitted_lid=lid[lashes], fitted_t=lash_t, consistent_deg=options.lash_max_turn_deg)
        grown = StrandSet.concatenate([grown, rows])
    grown = vary(grown, rng, length_jitter=options.length_jitter, rotation_jitter_deg=options.rotation_jitter_deg)
    lap("realism")
    strands = strands_from_set(grown, mesh, lash_segments=options.lash_segments)
    strands = replace(strands, colors=strand_colours(photo.pixels, strands, maps.full_resolution(hair, shape)))
    lap("output")
    counts = _counts(grown)
    facial = det.facial_hair
    if facial is not None:
        facial = replace(facial, strands=_facial_strands(facial, grown, counts))
    log.info("hair: %d up (%d added), %d low (%d added) in %.2f s", counts["up"], counts["up_added"], counts["low"],
             counts["low_added"], sum(seconds.values()))
    return HairResult(facial_hair=facial, strands=strands, strand_set=grown, maps=maps, zones=zones, traces=tuple(paths),
                      trace_region=np.where(keep, region, -1), trace_group=group, counts=counts, seconds=seconds)


def _labels_at(labels: np.ndarray, maps, uv: np.ndarray) -> np.ndarray:
    """The photo-space zone labels under work-space points ``uv`` ``(n, 2)`` (nearest pixel)."""
    xy = np.clip(np.round(maps.to_photo(uv)).astype(int), 0, [labels.shape[1] - 1, labels.shape[0] - 1])
    return labels[xy[:, 1], xy[:, 0]]


def _beard_area(hair: np.ndarray, facial: FacialHair, maps, fitted: StrandSet, face: float,
                min_untraced: float = 0.3) -> np.ndarray | None:
    """``H`` plus the beard's area where no hair could be traced (work-space pixels), or None
    when the traces already cover the beard.

    In the lower-face regions with hair, pixels whose colour differs from the skin, farther than
    0.01 face sizes from every fitted strand (there the traces already say where the hairs are)
    and within 0.03 face sizes of a ridge of ``H`` (farther, a colour difference is background or
    clothing). A dense beard whose hairs merge into one texture leaves such gaps over much of its
    area (measured: 37-65 % of the colour area on four such photos); a beard of separate hairs
    leaves 10-14 % (two photos and the synthetic planted beard), which the usual densification
    of ``H`` fills. The area is used when at least ``min_untraced`` of it is such a gap.
    """
    rows, cols = np.indices(hair.shape).reshape(2, -1)
    uv = np.stack([cols, rows], axis=1).astype(float)
    allowed = _labels_at(facial.allowed, maps, uv).reshape(hair.shape)
    differs = _labels_at(facial.differs, maps, uv).reshape(hair.shape)
    work_face = face / maps.scale
    traced = projection_mask(maps.to_work(fitted.points()[..., :2].reshape(-1, 2)).reshape(fitted.n_strands, -1, 2),
                             hair.shape) if fitted.n_strands else np.zeros(hair.shape, bool)
    far = cv2.distanceTransform((~traced).astype(np.uint8), cv2.DIST_L2, 3) > 0.01 * work_face
    near_ridge = cv2.distanceTransform((~hair).astype(np.uint8), cv2.DIST_L2, 3) <= 0.03 * work_face
    gaps = allowed & differs & far & near_ridge
    if gaps.sum() < min_untraced * max(int((allowed & differs).sum()), 1):
        return None
    return hair | gaps


def _lids_showing_lashes(hair: np.ndarray, labels: np.ndarray, maps, lids, min_share: float) -> np.ndarray:
    """``(L,) bool``: the lids whose part of the lash ring (its pixels nearest to that lid) has at
    least ``min_share`` of its pixels on hair ridges of ``H`` (work-space pixels): lash rows grow
    only where the lids show lashes."""
    rows, cols = np.indices(hair.shape).reshape(2, -1)
    uv = np.stack([cols, rows], axis=1).astype(float)
    ring = _labels_at(labels, maps, uv) == EYELASH
    out = np.zeros(len(lids.valid), bool)
    if not ring.any():
        return out
    lid, _, _ = lids.closest(maps.to_photo(uv[ring]))
    on = hair.reshape(-1)[ring]
    for k in np.nonzero(lids.valid)[0]:
        mine = lid == k
        out[k] = bool(mine.any() and on[mine].mean() >= min_share)
    return out


def _strand_set(params: StrandParameters, region: np.ndarray, width: float) -> StrandSet:
    s = params.roots.shape[0]
    return StrandSet(roots=params.roots, normals=params.normals,
                     direction=growth_direction(params.normals, params.azimuth, params.elevation),
                     length=params.length, width=np.full(s, width), radius=params.radius, theta=params.theta,
                     gravity=params.gravity, region=np.asarray(region, np.int64), added=np.zeros(s, bool))


def _stack_paths(paths: list[np.ndarray], size: int = 64) -> np.ndarray:
    """``(T, size, 2)``: long traces subsampled, short ones padded by repeating the tip
    (zero-length segments do not change the arc-length resampling)."""
    out = np.empty((len(paths), size, 2))
    for i, p in enumerate(paths):
        idx = np.minimum(np.round(np.linspace(0, p.shape[0] - 1, size)).astype(int), p.shape[0] - 1)
        if p.shape[0] <= size:
            idx = np.minimum(np.arange(size), p.shape[0] - 1)
        out[i] = p[idx]
    return out


def _facial_strands(facial: FacialHair, strands: StrandSet, counts: dict) -> dict:
    """Strands rooted in each lower-face region, and the brows' and lashes'."""
    h, w = facial.where.shape
    xy = np.clip(np.round(strands.roots[:, :2]).astype(int), 0, [w - 1, h - 1])
    at = facial.where[xy[:, 1], xy[:, 0]]
    low = np.isin(strands.region, (BEARD, MOUSTACHE))
    out = {name: int(np.sum(low & (at == k))) for k, name in enumerate(FACIAL_REGIONS)}
    out["brows"], out["lashes"] = counts["eyebrow"], counts["eyelash"]
    return out


def _counts(strands: StrandSet) -> dict:
    out = {}
    up = np.isin(strands.region, UPPER_REGIONS)
    out["up"] = int(up.sum())
    out["up_added"] = int((up & strands.added).sum())
    out["low"] = int((~up).sum())
    out["low_added"] = int((~up & strands.added).sum())
    for i, name in enumerate(REGIONS):
        sel = strands.region == i
        out[name] = int(sel.sum())
        out[name + "_added"] = int((sel & strands.added).sum())
    return out
