"""The hair stage, Algorithm 2: photo -> M, O, H -> traces -> groups -> fitted strands -> realism.

:func:`lifelike.hair.detection.detect_hairs` finds the hairs in 2D; :func:`grow_hair` puts their
roots on the face surface, groups and fits them (section 3.6), adds the strands that could not be
traced and the lash rows (section 3.7) and lays the result out as USD strands.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from lifelike.face.landmarks import NOSE_TOP
from lifelike.types import FaceMasks, Landmarks, Mesh, Photo, PixelSurface, Strands

from .attach import SurfaceSampler, mesh_attachment
from .colour import strand_colours
from .detection import Detection, detect_hairs, labels_at, work_pixels
from .facial import FACIAL_REGIONS, FacialHair
from .hanging import hanging_beard, hanging_strands
from .fitting import StrandParameters, cluster_hairs, fit_groups
from .lashes import EyelidSplines, agrees_with_template, assign_lids, eyelid_splines, fit_lashes, lash_rows
from .options import HairOptions
from .orientation import OrientationMaps
from .realism import StrandSet, densify, projection_mask, vary
from .solver import resample_arclength
from .strand_model import SEGMENTS, growth_direction, taper_widths
from .zones import BEARD, EYEBROW, EYELASH, MOUSTACHE, REGIONS, UPPER_REGIONS, HairZones

__all__ = ["HairOptions", "HairResult", "Detection", "detect_hairs", "grow_hair", "strands_from_set"]

log = logging.getLogger(__name__)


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
    seconds: dict[str, float] = {}
    lap = _stopwatch(seconds)
    face = landmarks.face_size
    det = detect_hairs(photo.pixels, landmarks, masks, options=options, wrinkle_mask=wrinkle_mask, lap=lap,
                       reuse=detection)
    maps = det.maps
    sampler = SurfaceSampler(surface, max_snap=0.12 * face)
    lids = eyelid_splines(landmarks, sampler)
    traced = _traces_on_surface(det, sampler, lids, options)
    hairs, lashes = traced.split()
    traced.group[hairs] = _groups(traced.region[hairs], traced.observed[hairs], landmarks, options, face, rng)
    # The 4 eyelash groups are the lid lines (section 3.6).
    traced.group[lashes] = traced.group.max(initial=-1) + 1 + traced.lid[lashes]
    lap("grouping")
    width = options.width_px * maps.scale
    fitted, lashes_fitted = _fit(traced, lids, options, width)
    lap("fitting")
    grown = fitted
    if options.densify and fitted.n_strands >= 3:
        grown = _densified(fitted, det, sampler, options, rng, face, width)
    hanging = _hanging(photo, landmarks, det, sampler, rng, width) if options.hanging_beard else None
    if hanging is not None:
        grown = StrandSet.concatenate([grown, hanging])
    lap("hanging")
    shown = (_lids_showing_lashes(det.hair, det.zones.label, maps, lids, options.lash_min_evidence)
             if options.lash_rows else None)
    if shown is not None and shown.any():
        lash_params, lash_lid, lash_t = lashes_fitted
        elevation = float(np.deg2rad(np.asarray(options.elevation_deg, float))[EYELASH])
        rows = lash_rows(replace(lids, valid=lids.valid & shown), rng, elevation=elevation, width=width,
                         counts=options.lash_count, length=options.lash_length, curl=options.lash_curl,
                         fitted=lash_params, fitted_lid=lash_lid, fitted_t=lash_t,
                         consistent_deg=options.lash_max_turn_deg)
        grown = StrandSet.concatenate([grown, rows])
    grown = vary(grown, rng, length_jitter=options.length_jitter, rotation_jitter_deg=options.rotation_jitter_deg)
    lap("realism")
    strands = strands_from_set(grown, mesh, lash_segments=options.lash_segments)
    hair_mask = maps.full_resolution(det.hair, (photo.height, photo.width))
    strands = replace(strands, colors=strand_colours(photo.pixels, strands, hair_mask))
    lap("output")
    counts = _counts(grown)
    counts["hanging"] = 0 if hanging is None else hanging.n_strands
    facial = det.facial_hair
    if facial is not None:
        facial = replace(facial, strands=_facial_strands(facial, grown, counts))
    log.info("hair: %d up (%d added), %d low (%d added) in %.2f s", counts["up"], counts["up_added"], counts["low"],
             counts["low_added"], sum(seconds.values()))
    return HairResult(facial_hair=facial, strands=strands, strand_set=grown, maps=maps, zones=det.zones,
                      traces=tuple(traced.paths), trace_region=np.where(traced.keep, traced.region, -1),
                      trace_group=traced.group, counts=counts, seconds=seconds)


def _stopwatch(seconds: dict[str, float]):
    """A ``lap(name)`` that records in ``seconds`` the wall time since the previous lap."""
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        seconds[name] = now - clock
        clock = now

    return lap


@dataclass
class _Traces:
    """The traced hairs of one photo on the face surface, ``T`` of them; the fit updates them.

    Attributes
    ----------
    paths : list of (n_i, 2) float
        Root first, photo pixels (a fitted lash gets its root on the lid put in front).
    region : (T,) int64
        Zone of each trace (-1: none).
    observed : (T, SEGMENTS + 1, 2) float
        The traces resampled by arc length (Eq. (3.10)'s observation).
    roots, normals : (T, 3) float
        Root on the surface and the skin normal there.
    lid, t0 : (T,) int64, (T,) float
        Eyelash traces: their lid and the root's place along it (:func:`assign_lids`).
    keep : (T,) bool
        Traces that are fitted (root on the surface, in a zone, lashes off the lid's edge).
    group : (T,) int64
        k-means group (-1: dropped).
    """

    paths: list
    region: np.ndarray
    observed: np.ndarray
    roots: np.ndarray
    normals: np.ndarray
    lid: np.ndarray
    t0: np.ndarray
    keep: np.ndarray
    group: np.ndarray

    def split(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T,) bool`` each: the kept hairs and the kept eyelashes."""
        is_lash = self.region == EYELASH
        return self.keep & ~is_lash, self.keep & is_lash


def _traces_on_surface(det: Detection, sampler: SurfaceSampler, lids: EyelidSplines,
                       options: HairOptions) -> _Traces:
    """Roots of the detected traces on the surface, eyelash traces on their lids (section 3.6.5)."""
    paths, region = list(det.traces), det.region
    is_lash = region == EYELASH
    lid = np.zeros(len(paths), np.int64)
    t0 = np.zeros(len(paths))
    lash_ok = ~is_lash
    if is_lash.any():
        lid[is_lash], t0[is_lash], lash_ok[is_lash] = assign_lids(
            lids, [paths[i] for i in np.nonzero(is_lash)[0]], min_angle_deg=options.lash_min_angle_deg)
    roots_xy = np.array([p[0] for p in paths]) if paths else np.zeros((0, 2))
    roots, normals, ok = sampler(roots_xy)
    observed = (resample_arclength(_stack_paths(paths), SEGMENTS + 1) if paths
                else np.zeros((0, SEGMENTS + 1, 2)))
    return _Traces(paths=paths, region=region, observed=observed, roots=roots, normals=normals, lid=lid, t0=t0,
                   keep=ok & (region >= 0) & lash_ok, group=np.full(len(paths), -1, np.int64))


def _fit(traced: _Traces, lids: EyelidSplines, options: HairOptions,
         width: float) -> tuple[StrandSet, tuple[StrandParameters, np.ndarray, np.ndarray]]:
    """Fit the grouped hairs (Eq. (3.10)) and the lashes on their lids (section 3.6.5).

    Lashes whose fit runs far from the lash template are dropped (``traced.keep`` and
    ``traced.group`` updated); each kept lash's trace gets its root on the lid in front.

    Returns
    -------
    fitted : StrandSet
        The fitted hairs, then the fitted lashes.
    lashes : (StrandParameters, (L,) int64, (L,) float)
        The fitted lashes' parameters, lids and places along them.
    """
    hairs, lashes = traced.split()
    region, lid = traced.region, traced.lid
    elev = np.deg2rad(np.asarray(options.elevation_deg, float))
    params = fit_groups(traced.observed[hairs], traced.roots[hairs], traced.normals[hairs], elev[region[hairs]],
                        traced.group[hairs], n_jobs=options.n_jobs)
    lash_params, lash_t = fit_lashes(traced.observed[lashes], lids, lid[lashes], traced.t0[lashes], elev[EYELASH],
                                     curl=options.lash_curl, slide=options.lash_slide)
    agree = agrees_with_template(lids, lash_params, lid[lashes], lash_t, max_deg=options.lash_max_turn_deg)
    lash_params = StrandParameters(*(getattr(lash_params, f)[agree] for f in StrandParameters.__dataclass_fields__))
    lash_t = lash_t[agree]
    traced.keep[np.nonzero(lashes)[0][~agree]] = False
    lashes &= traced.keep
    traced.group[~traced.keep] = -1
    for i, root in zip(np.nonzero(lashes)[0], lash_params.roots):
        traced.paths[i] = np.vstack([root[:2], traced.paths[i]])  # the trace from the root found on the lid
    fitted = StrandSet.concatenate([_strand_set(params, region[hairs], width),
                                    _strand_set(lash_params, np.full(lash_t.size, EYELASH), width)])
    return fitted, (lash_params, lid[lashes], lash_t)


def _densified(fitted: StrandSet, det: Detection, sampler: SurfaceSampler, options: HairOptions,
               rng: np.random.Generator, face: float, width: float) -> StrandSet:
    """Section 3.7.1: strands added where ``H`` (or a dense beard's area) has no fitted strand."""
    maps, hair, labels = det.maps, det.hair, det.zones.label

    def attach(uv):
        return sampler(maps.to_photo(uv))

    def region_at(uv):
        lab = labels_at(labels, maps, uv).astype(np.int64)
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
    return densify(fitted, target, maps.to_work, attach, region_at, rng, thickness=thick,
                   max_added_fraction=budget)


def _hanging(photo: Photo, landmarks: Landmarks, det: Detection, sampler: SurfaceSampler, rng: np.random.Generator,
             width: float) -> StrandSet | None:
    """Strands of a beard hanging below the beard zone (section 3.6), None when none hangs."""
    beard = hanging_beard(photo.pixels, landmarks, det.facial_hair, det.zones.label, scale=det.maps.scale)
    if beard is None:
        return None
    return hanging_strands(beard, sampler, rng, width=width, face=landmarks.face_size)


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
    uv = work_pixels(hair.shape)
    allowed = labels_at(facial.allowed, maps, uv).reshape(hair.shape)
    differs = labels_at(facial.differs, maps, uv).reshape(hair.shape)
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
    uv = work_pixels(hair.shape)
    ring = labels_at(labels, maps, uv) == EYELASH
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
