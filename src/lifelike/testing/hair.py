"""Synthetic hair with known answers: the thesis's half-sphere protocol (section 3.8, Table 3.1) and
strands drawn over a face image, for tests and benchmarks.

Parameter bands reproduce Fig. 3.4's variety on a unit sphere (lengths in sphere radii): row 1 short
to long straight hairs, row 2 increasingly curly coils, row 3 increasing gravity. Each band is a
box of ranges; see ``docs/design/hair.md`` ("Fitting").
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lifelike.hair.strand_model import SEGMENTS, growth_direction, helix_frame, strand_points

__all__ = ["BANDS", "SphereStrands", "half_sphere_strands", "draw_strands", "HairScene", "face_hair_scene",
           "LashScene", "eyelash_scene",
           "scale_landmarks"]

#: ``(name, length, radius, |theta|, gravity)`` ranges; 3 rows x 5 columns like Table 3.1.
BANDS = (
    ("(1,1) short straight", (0.03, 0.06), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    ("(1,2) straight", (0.06, 0.10), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    ("(1,3) straight", (0.10, 0.15), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    ("(1,4) long straight", (0.15, 0.22), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    ("(1,5) longest straight", (0.22, 0.30), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    ("(2,1) wavy", (0.15, 0.25), (0.003, 0.006), (0.10, 0.25), (0.0, 0.0)),
    ("(2,2) loose curl", (0.15, 0.25), (0.005, 0.010), (0.25, 0.45), (0.0, 0.0)),
    ("(2,3) curl", (0.15, 0.25), (0.008, 0.015), (0.45, 0.70), (0.0, 0.0)),
    ("(2,4) tight curl", (0.15, 0.25), (0.010, 0.020), (0.70, 0.95), (0.0, 0.0)),
    ("(2,5) coil", (0.15, 0.25), (0.015, 0.025), (0.95, 1.20), (0.0, 0.0)),
    ("(3,1) light gravity", (0.10, 0.25), (0.0, 0.005), (0.10, 0.40), (0.2, 0.5)),
    ("(3,2) gravity", (0.10, 0.25), (0.0, 0.005), (0.10, 0.40), (0.5, 1.0)),
    ("(3,3) gravity", (0.10, 0.25), (0.0, 0.005), (0.10, 0.40), (1.0, 2.0)),
    ("(3,4) heavy gravity", (0.10, 0.25), (0.0, 0.005), (0.10, 0.40), (2.0, 3.0)),
    ("(3,5) heaviest gravity", (0.10, 0.25), (0.0, 0.005), (0.10, 0.40), (3.0, 4.0)),
)


@dataclass(frozen=True)
class SphereStrands:
    """Strands grown along the normals of a unit half-sphere facing the camera.

    Attributes
    ----------
    roots, normals : (S, 3) float64
        On the sphere ``|p| = 1``, ``z <= 0`` (toward the camera).
    length, radius, theta, gravity : (S,) float64
        True parameters.
    band : (S,) int64
        Index into :data:`BANDS`.
    points : (S, s + 1, 3) float64
        True strand points.
    """

    roots: np.ndarray
    normals: np.ndarray
    length: np.ndarray
    radius: np.ndarray
    theta: np.ndarray
    gravity: np.ndarray
    band: np.ndarray
    points: np.ndarray


def half_sphere_strands(rng: np.random.Generator, per_band: int = 10, *, bands=BANDS,
                        max_polar_deg: float = 80.0, segments: int = SEGMENTS) -> SphereStrands:
    """Sample ``per_band`` strands in each band (150 for the thesis's protocol).

    Roots are uniform on the half-sphere cap within ``max_polar_deg`` of the view axis; each strand
    grows along its normal (the thesis's model), with a random coil sign.
    """
    n = per_band * len(bands)
    band = np.repeat(np.arange(len(bands)), per_band)
    cos_max = np.cos(np.deg2rad(max_polar_deg))
    cz = rng.uniform(cos_max, 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    sz = np.sqrt(1 - cz * cz)
    normals = np.stack([sz * np.cos(phi), sz * np.sin(phi), -cz], axis=1)
    def draw(i):
        lo = np.array([b[i][0] for b in bands])[band]
        hi = np.array([b[i][1] for b in bands])[band]
        return rng.uniform(lo, hi)
    length, radius, turn, gravity = draw(1), draw(2), draw(3), draw(4)
    theta = turn * rng.choice([-1.0, 1.0], n)
    frames = helix_frame(growth_direction(normals, np.zeros(n), np.full(n, np.pi / 2)), normals)
    pts = strand_points(normals, frames, length, radius, theta, gravity, segments=segments)
    return SphereStrands(normals.copy(), normals, length, radius, theta, gravity, band, pts)


def draw_strands(image: np.ndarray, points_2d: list, widths, colour, *, supersample: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draw polylines of given widths into an image, anti-aliased, and return their ground truth.

    Parameters
    ----------
    image : (h, w, 3) float32
        Drawn into a copy.
    points_2d : list of (k_i, 2) float
        Strand polylines in pixel coordinates.
    widths : sequence of float
        Width of each strand at its root (pixels); it tapers to 30% at the tip.
    colour : (3,) float or (S, 3)
        Hair colour(s).

    Returns
    -------
    image : (h, w, 3) float32
    coverage : (h, w) float32
        Hair coverage in [0, 1].
    orientation : (h, w) float32
        Direction (radians, period pi) of the strand covering each pixel most (NaN elsewhere).
    """
    h, w = image.shape[:2]
    colour = np.broadcast_to(np.asarray(colour, np.float32), (len(points_2d), 3))
    out = image.astype(np.float32).copy()
    cover = np.zeros((h, w), np.float32)
    orient = np.full((h, w), np.nan, np.float32)
    best = np.zeros((h, w), np.float32)
    shift = 4
    for p, wd, col in zip(points_2d, widths, colour):
        p = np.asarray(p, float)
        x0, y0 = np.floor(p.min(axis=0) - wd - 2).astype(int)
        x1, y1 = np.ceil(p.max(axis=0) + wd + 2).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            continue
        ss = supersample
        tile = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.uint8)
        ang_tile = np.zeros(((y1 - y0), (x1 - x0)), np.float32)
        q = (p - [x0, y0] + 0.5) * ss - 0.5
        segs = len(q) - 1
        for i in range(segs):
            t = max(1, int(round(wd * ss * (1 - 0.7 * i / max(segs, 1)))))
            a = np.round(q[i] * (1 << shift)).astype(np.int32)
            b = np.round(q[i + 1] * (1 << shift)).astype(np.int32)
            cv2.line(tile, tuple(a), tuple(b), 255, t, cv2.LINE_8, shift)
        alpha = cv2.resize(tile.astype(np.float32) / 255.0, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        d = np.diff(p, axis=0)
        seg_ang = np.arctan2(d[:, 1], d[:, 0]) % np.pi
        # Orientation of each covered pixel: the nearest segment's direction.
        yy, xx = np.nonzero(alpha > 0.05)
        if yy.size:
            c = np.stack([xx + x0, yy + y0], axis=1).astype(float)
            mid = 0.5 * (p[1:] + p[:-1])
            near = np.argmin(((c[:, None, :] - mid[None]) ** 2).sum(axis=2), axis=1)
            ang_tile[yy, xx] = seg_ang[near]
        region = (slice(y0, y1), slice(x0, x1))
        take = alpha > best[region]
        orient[region][take] = ang_tile[take]
        best[region] = np.maximum(best[region], alpha)
        out[region] = out[region] * (1 - alpha[..., None]) + col[None, None, :] * alpha[..., None]
        cover[region] = 1 - (1 - cover[region]) * (1 - alpha)
    return out, cover, orient


@dataclass(frozen=True)
class HairScene:
    """A skin-coloured face with planted model strands, and the truth.

    Attributes
    ----------
    image : (h, w, 3) float32
    coverage : (h, w) float32
        Hair coverage of each pixel.
    orientation : (h, w) float32
        True hair direction (radians, period pi), NaN off hair.
    strands_2d : tuple of (k, 2) float64
        Planted strands, root first, pixels.
    region : (S,) int64
        Zone of each planted strand.
    landmarks : Landmarks
    masks : FaceMasks
    """

    image: np.ndarray
    coverage: np.ndarray
    orientation: np.ndarray
    strands_2d: tuple
    region: np.ndarray
    landmarks: object
    masks: object


def scale_landmarks(landmarks, factor: float):
    """The same face photographed ``factor`` times larger (all image-space coordinates scaled)."""
    from dataclasses import replace as _replace
    return _replace(landmarks, points=landmarks.points * factor, box=np.asarray(landmarks.box) * factor)


def face_hair_scene(landmarks, masks, normals: np.ndarray, rng: np.random.Generator, *, n_beard: int = 500,
                    n_brow: int = 50, scale: int = 1, width_px: float = 1.3, bald: bool = False,
                    colour=(0.16, 0.11, 0.08)) -> HairScene:
    """Plant model strands on a skin-coloured render of a real photo's face geometry.

    The face is shaded from ``normals`` (the photo's pixel surface; covered pixels only, flat
    elsewhere) over a textured skin albedo (pores, freckles, moles); strands are rooted at random
    in the beard and eyebrow zones, grown with the strand model at 20 degrees above the skin (beard:
    pointing down +-40 deg; eyebrows: outward along the brow), drawn with ``width_px`` at ``scale``
    1 and ``width_px * scale`` when the same scene is rendered ``scale`` times larger.

    Parameters
    ----------
    landmarks, masks
        Of the base (scale 1) photo.
    normals : (h, w, 3) float
        Base-resolution surface normals (0 where uncovered).
    rng : numpy.random.Generator
    scale : int
        Linear magnification (1, 2, 4 give 1, 4, 16 MP from a 1 MP photo).
    bald : bool
        Plant nothing (a bald face: no hair may be found).
    """
    from lifelike.face.landmarks import NOSE_TOP
    from lifelike.face.regions import face_masks

    from lifelike.hair.zones import BEARD, EYEBROW, MOUSTACHE, hair_zones
    from lifelike.hair.fitting import initial_azimuth

    h, w = masks.face.shape
    from lifelike.testing.faces import skin_albedo
    albedo = skin_albedo(h, w, rng)
    n = np.where(np.linalg.norm(normals, axis=2, keepdims=True) > 0.5, normals, [0.0, 0.0, -1.0])
    light = np.array([-0.3, -0.4, -0.87])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    base = np.clip(albedo * shade[..., None], 0, 1).astype(np.float32)
    big_h, big_w = h * scale, w * scale
    image = base if scale == 1 else cv2.resize(base, (big_w, big_h), interpolation=cv2.INTER_CUBIC)
    image = np.clip(image + rng.normal(0, 0.006, image.shape).astype(np.float32), 0, 1)
    lm = scale_landmarks(landmarks, scale) if scale != 1 else landmarks
    big_masks = face_masks(lm, (big_h, big_w)) if scale != 1 else masks
    zones = hair_zones(landmarks, masks, detect_glasses=False)
    strands, regions = [], []
    if not bald:
        for reg, count in ((BEARD, n_beard), (EYEBROW, n_brow)):
            sel = np.argwhere(np.isin(zones.label, [reg, MOUSTACHE] if reg == BEARD else [reg]))
            if sel.size == 0 or count == 0:
                continue
            pick = sel[rng.choice(sel.shape[0], min(count, sel.shape[0]), replace=False)][:, ::-1].astype(float)
            m = pick.shape[0]
            if reg == BEARD:
                ang = np.pi / 2 + rng.uniform(-0.7, 0.7, m)
                length = rng.uniform(12, 30, m)
            else:
                out = np.sign(pick[:, 0] - landmarks.points[NOSE_TOP, 0])
                ang = np.where(out > 0, 0.0, np.pi) + rng.uniform(-0.35, 0.35, m) - out * 0.2
                length = rng.uniform(8, 16, m)
            nrm = n[np.round(pick[:, 1]).astype(int), np.round(pick[:, 0]).astype(int)]
            elev = np.full(m, np.deg2rad(20.0))
            az, fore = initial_azimuth(nrm, elev, np.stack([np.cos(ang), np.sin(ang)], axis=1))
            frames = helix_frame(growth_direction(nrm, az, elev), nrm)
            roots = np.column_stack([pick, np.zeros(m)])
            pts = strand_points(roots, frames, length / fore, rng.uniform(0, 0.8, m),
                                rng.uniform(0.05, 0.3, m) * rng.choice([-1, 1], m), rng.uniform(0, 0.3, m))
            strands += [p[:, :2] * scale + (scale - 1) / 2 for p in pts]
            regions += [reg] * m
    widths = np.full(len(strands), width_px * scale)
    cols = np.clip(np.asarray(colour) * rng.uniform(0.8, 1.2, (len(strands), 1)), 0, 1)
    image, cover, orient = draw_strands(image, strands, widths, cols)
    return HairScene(image=image, coverage=cover, orientation=orient, strands_2d=tuple(strands),
                     region=np.asarray(regions, np.int64), landmarks=lm, masks=big_masks)


@dataclass(frozen=True)
class LashScene:
    """Eyelashes with known roots on four synthetic lids whose bases are hidden (section 3.6.5).

    Attributes
    ----------
    lids : lifelike.hair.lashes.EyelidSplines
        Upper and lower lids of two eyes on a curved surface (depth varies along each lid).
    lid : (S,) int64
    t : (S,) float64
        True root parameters along the lids.
    roots : (S, 3) float64
    points : (S, s + 1, 3) float64
        True lash points.
    observed : (S, K, 2) float64
        The visible part (the first ``hidden`` fraction of each lash removed), ``K`` points by arc length.
    hidden : (S,) float64
    curl : (L,) float64
        True curl ``g`` of each lid line (shared by its lashes, the model's groups).
    elevation : float
    """

    lids: object
    lid: np.ndarray
    t: np.ndarray
    roots: np.ndarray
    points: np.ndarray
    observed: np.ndarray
    hidden: np.ndarray
    curl: np.ndarray
    elevation: float


def eyelash_scene(rng: np.random.Generator, per_lid: int = 30, *, eye_width: float = 60.0,
                  elevation_deg: float = 50.0, hidden=(0.15, 0.4), tilt_deg=(25.0, 55.0),
                  length=(0.2, 0.35), samples: int = SEGMENTS + 1) -> LashScene:
    """``per_lid`` lashes on each of four lids, slanted ``tilt_deg`` off the lid normal (either way).

    The surface is the bowl ``z = 0.002 |xy - c|^2`` (pixels) with its true normals; lash lengths
    are ``length`` eye widths, the curl of each line is drawn per lid (upper: up, lower: down).
    """
    from lifelike.hair.lashes import eyelid_splines_from_curves

    centre = np.array([200.0, 150.0])

    def sampler(xy):
        d = np.asarray(xy, float) - centre
        z = 0.002 * np.sum(d * d, axis=1)
        nrm = np.column_stack([0.004 * d, -np.ones(len(d))])
        return np.column_stack([xy, z]), nrm / np.linalg.norm(nrm, axis=1, keepdims=True), np.ones(len(d), bool)

    curves, upper = [], []
    for cx in (130.0, 270.0):
        x = np.linspace(cx - eye_width / 2, cx + eye_width / 2, 9)
        inner_first = x if cx > centre[0] else x[::-1]
        for up in (False, True):
            bow = (1.0 - ((inner_first - cx) / (eye_width / 2)) ** 2) * eye_width * (0.25 if up else 0.15)
            curves.append(np.column_stack([inner_first, 150.0 + (-bow if up else bow)]))
            upper.append(up)
    lids = eyelid_splines_from_curves(curves, upper, sampler, down=(0.0, 1.0))
    n_lids = len(curves)
    lid = np.repeat(np.arange(n_lids), per_lid)
    s = lid.size
    t = rng.uniform(0.15, 0.9, s)
    curl = np.where(lids.upper, rng.uniform(-1.0, -0.3, n_lids), rng.uniform(0.2, 0.6, n_lids))
    roots, nrm = lids.at(lid, t)
    out = lids.outward_at(lid, t)
    a = np.deg2rad(rng.uniform(*tilt_deg, s)) * rng.choice([-1.0, 1.0], s)
    d2 = np.column_stack([np.cos(a) * out[:, 0] - np.sin(a) * out[:, 1], np.sin(a) * out[:, 0] + np.cos(a) * out[:, 1]])
    from lifelike.hair.fitting import initial_azimuth

    elev = np.full(s, np.deg2rad(elevation_deg))
    az, _ = initial_azimuth(nrm, elev, d2)
    ln = rng.uniform(*length, s) * eye_width
    pts = strand_points(roots, helix_frame(growth_direction(nrm, az, elev), nrm), ln, 0.0, 0.0, curl[lid])
    hid = rng.uniform(*hidden, s)
    from lifelike.hair.solver import resample_arclength

    dense = resample_arclength(pts[..., :2], 201)
    obs = np.stack([resample_arclength(dense[i:i + 1, int(round(h * 200)):], samples)[0] for i, h in enumerate(hid)])
    return LashScene(lids=lids, lid=lid, t=t, roots=roots, points=pts, observed=obs, hidden=hid, curl=curl,
                     elevation=float(np.deg2rad(elevation_deg)))
