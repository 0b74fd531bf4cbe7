"""Further realism, section 3.7: density (Eq. 3.15), seeded variations (Eq. 3.16), and the removal
of hair blobs that are wrinkles (section 5.3).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Callable

import cv2
import numpy as np
from scipy.spatial import cKDTree
from skimage.measure import label

from .strand_model import SEGMENTS, helix_frame, strand_points

__all__ = ["StrandSet", "projection_mask", "density_deficit", "densify", "vary", "remove_wrinkle_blobs"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StrandSet:
    """Strands by their parameters, ``F(p, n, l, w, r, theta, g)`` of Eq. (3.7).

    Attributes
    ----------
    roots, normals, direction : (S, 3) float64
        ``p``, the skin normal at ``p``, and the growth direction ``n`` (unit).
    length, width, radius, theta, gravity : (S,) float64
        ``l``, ``w``, ``r``, ``theta``, ``g`` (lengths in photo pixels).
    region : (S,) int64
    added : (S,) bool
        True for the hairs the density step created.
    """

    roots: np.ndarray
    normals: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    width: np.ndarray
    radius: np.ndarray
    theta: np.ndarray
    gravity: np.ndarray
    region: np.ndarray
    added: np.ndarray

    @property
    def n_strands(self) -> int:
        return int(self.roots.shape[0])

    def points(self, segments: int = SEGMENTS) -> np.ndarray:
        """``(S, segments + 1, 3)`` points, Eq. (3.7)."""
        frames = helix_frame(self.direction, self.normals)
        return strand_points(self.roots, frames, self.length, self.radius, self.theta, self.gravity,
                             segments=segments)

    def reposed(self, root_offset: np.ndarray, rotation: np.ndarray | None = None) -> "StrandSet":
        """Eq. (5.1): ``F(p + dp, n + dn, l, w, r, theta, g)`` for an expression.

        Parameters
        ----------
        root_offset : (S, 3) float
            ``dp``: how far each root's triangle point moved (barycentric transfer).
        rotation : (S, 3, 3) float, optional
            How each root's triangle turned; applied to ``n`` and ``N`` (gives ``dn``).
        """
        if rotation is None:
            return replace(self, roots=self.roots + root_offset)
        turn = lambda v: np.einsum("sij,sj->si", rotation, v)  # noqa: E731
        return replace(self, roots=self.roots + root_offset, direction=turn(self.direction), normals=turn(self.normals))

    def take(self, index) -> "StrandSet":
        return StrandSet(*(getattr(self, f)[index] for f in self.__dataclass_fields__))

    @staticmethod
    def concatenate(parts: list["StrandSet"]) -> "StrandSet":
        return StrandSet(*(np.concatenate([getattr(p, f) for p in parts]) for f in StrandSet.__dataclass_fields__))


def projection_mask(points_2d: np.ndarray, shape: tuple[int, int], thickness: int = 1) -> np.ndarray:
    """``pi(F)``: the orthographic projection of strands drawn as polylines.

    Parameters
    ----------
    points_2d : (S, K, 2) float
        Projected strand points in the mask's pixel coordinates.

    Returns
    -------
    (h, w) bool
    """
    mask = np.zeros(shape, np.uint8)
    if points_2d.shape[0]:
        cv2.polylines(mask, list(np.round(points_2d * 16).astype(np.int32)), False, 1,
                      thickness=max(1, int(thickness)), lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def density_deficit(hair: np.ndarray, projected: np.ndarray) -> int:
    """Eq. (3.15) as the text describes it: ``G`` > 0 asks for more hairs, < 0 means too many.

    ``G = sum H (1 - pi(F) (+) D) - sum pi(F) (1 - H (+) D)``, ``D`` a 5x5 dilation: hair pixels
    farther than 2 px from every strand, minus strand pixels farther than 2 px from every hair
    pixel. (The product printed in Eq. (3.15) only counts hair pixels *next to* strands, so it
    never asks for hairs in the uncovered areas where the text grows them.)
    """
    ker = np.ones((5, 5), np.uint8)
    near_strand = cv2.dilate(projected.astype(np.uint8), ker).astype(bool)
    near_hair = cv2.dilate(hair.astype(np.uint8), ker).astype(bool)
    return int(np.sum(hair & ~near_strand)) - int(np.sum(projected & ~near_hair))


def densify(strands: StrandSet, hair: np.ndarray, to_mask: Callable[[np.ndarray], np.ndarray],
            attach: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
            region_at: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator, *,
            thickness: int = 1, max_rounds: int = 8, max_added_fraction: float = 1.0,
            centre: float = 0.5, min_on_hair: float = 0.7) -> StrandSet:
    """Add hairs where the projected strands leave hair pixels uncovered, section 3.7.1.

    Each round computes ``G`` (Eq. 3.15); while it is positive, new roots are drawn (with ``rng``)
    among hair pixels not within the 5x5 dilation of ``pi(F)``, spaced by half a median strand,
    as many as ``G`` over a strand's mean projected area; each new hair averages the parameters of
    the three strands with the nearest roots (``F^k = mean of F^i``, i = 1..3).

    Parameters
    ----------
    strands : StrandSet
    hair : (h, w) bool
        ``H`` at the mask resolution.
    to_mask : callable
        Photo ``(n, 2)`` xy -> mask pixel coordinates.
    attach : callable
        Mask pixel coordinates ``(n, 2)`` -> ``(roots (n, 3), normals (n, 3), ok (n,))``.
    region_at : callable
        Mask pixel coordinates ``(n, 2)`` -> region label ``(n,)`` (-1: none).
    rng : numpy.random.Generator
    thickness : int
        Line width of ``pi(F)`` in mask pixels (a hair's width in ``H``).
    max_rounds : int
    max_added_fraction : float
        Never add more than this fraction of the fitted hairs.
    centre : float
        Each new hair's root moves back along its own projection by this fraction of the
        projection (0.5: the hair is centred on the drawn pixel), where the skin and the region
        allow: a pixel of ``H`` drawn at random lies anywhere along a hair, so a hair grown *from*
        it runs past the hair's tip half its length on average.

    Returns
    -------
    StrandSet
        The input followed by the added strands (``added`` True).
    """
    if strands.n_strands < 3:
        return strands
    budget = int(max_added_fraction * strands.n_strands)
    current = strands
    for _ in range(max_rounds):
        pts = to_mask(current.points()[..., :2].reshape(-1, 2)).reshape(current.n_strands, -1, 2)
        proj = projection_mask(pts, hair.shape, thickness)
        g = density_deficit(hair, proj)
        added_so_far = current.n_strands - strands.n_strands
        if g <= 0 or added_so_far >= budget:
            break
        per_strand = max(1.0, proj.sum() / current.n_strands)
        want = int(min(np.ceil(g / per_strand), budget - added_so_far))
        dil = cv2.dilate(proj.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        cand = np.argwhere(hair & ~dil)[:, ::-1].astype(float)  # (x, y) mask pixels
        if cand.size == 0 or want <= 0:
            break
        cand = cand[rng.permutation(cand.shape[0])]
        spacing = 0.5 * float(np.median(np.linalg.norm(pts[:, -1] - pts[:, 0], axis=1)))
        chosen = _spaced(cand, max(spacing, 1.0), want)
        roots, normals, ok = attach(chosen)
        regions = region_at(chosen)
        ok &= regions >= 0
        if not ok.any():
            break
        roots, normals, regions = roots[ok], normals[ok], regions[ok]
        new = _average_neighbours(current, roots, normals, regions)
        if new.n_strands == 0:
            break
        if centre > 0:
            new = _centred(new, to_mask, attach, region_at, centre)
        if min_on_hair > 0:
            near = cv2.dilate(hair.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            new = new.take(_share_on(new, to_mask, near) >= min_on_hair)
            if new.n_strands == 0:
                break
        current = StrandSet.concatenate([current, new])
    log.debug("density: %d hairs added", current.n_strands - strands.n_strands)
    return current


def _centred(new: StrandSet, to_mask, attach, region_at, fraction: float) -> StrandSet:
    pts = to_mask(new.points()[..., :2].reshape(-1, 2)).reshape(new.n_strands, -1, 2)
    back = pts[:, 0] - fraction * (pts[:, -1] - pts[:, 0])
    roots, normals, ok = attach(back)
    ok &= region_at(back) == new.region
    return replace(new, roots=np.where(ok[:, None], roots, new.roots), normals=np.where(ok[:, None], normals, new.normals))


def _share_on(strands: StrandSet, to_mask, near: np.ndarray) -> np.ndarray:
    """``(S,)``: share of each strand's points that project onto ``near``."""
    pts = np.round(to_mask(strands.points()[..., :2].reshape(-1, 2))).astype(int)
    h, w = near.shape
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    on = np.zeros(pts.shape[0], bool)
    on[inside] = near[pts[inside, 1], pts[inside, 0]]
    return on.reshape(strands.n_strands, -1).mean(axis=1)


def _spaced(cand: np.ndarray, spacing: float, want: int) -> np.ndarray:
    tree = cKDTree(cand)
    taken = np.zeros(cand.shape[0], bool)
    out = []
    for i in range(cand.shape[0]):
        if taken[i]:
            continue
        out.append(i)
        if len(out) >= want:
            break
        taken[tree.query_ball_point(cand[i], spacing)] = True
    return cand[out]


def _average_neighbours(strands: StrandSet, roots, normals, regions) -> StrandSet:
    parts = []
    for reg in np.unique(regions):
        same = np.nonzero(strands.region == reg)[0]
        if same.size == 0:
            continue
        sel = regions == reg
        k = min(3, same.size)
        _, nn = cKDTree(strands.roots[same, :2]).query(roots[sel, :2], k=k)
        nn = same[np.asarray(nn).reshape(sel.sum(), k)]
        d = strands.direction[nn].mean(axis=1)
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        mean = lambda a: a[nn].mean(axis=1)  # noqa: E731
        parts.append(StrandSet(roots[sel], normals[sel], d, mean(strands.length), mean(strands.width),
                               mean(strands.radius), mean(strands.theta), mean(strands.gravity),
                               np.full(sel.sum(), reg, np.int64), np.ones(sel.sum(), bool)))
    return StrandSet.concatenate(parts) if parts else strands.take(slice(0, 0))


def vary(strands: StrandSet, rng: np.random.Generator, *, length_jitter: float = 0.05,
         rotation_jitter_deg: float = 1.0) -> StrandSet:
    """Eq. (3.16): ``F(p, n + lambda_r, l + lambda_l, ...)`` with seeded small variations.

    ``lambda_l``: the length scaled by ``1 + U(-length_jitter, length_jitter)``; ``lambda_r``:
    ``n`` rotated about the three image axes by ``U(-1, 1)`` times ``rotation_jitter_deg`` each.
    """
    s = strands.n_strands
    lam_l = rng.uniform(-length_jitter, length_jitter, s)
    ang = np.deg2rad(rotation_jitter_deg) * rng.uniform(-1.0, 1.0, (s, 3))
    d = strands.direction.copy()
    for axis in range(3):
        c, sn = np.cos(ang[:, axis]), np.sin(ang[:, axis])
        i, j = [a for a in range(3) if a != axis]
        di, dj = d[:, i].copy(), d[:, j].copy()
        d[:, i], d[:, j] = c * di - sn * dj, sn * di + c * dj
    return replace(strands, direction=d, length=strands.length * (1.0 + lam_l))


def remove_wrinkle_blobs(hair: np.ndarray, wrinkles: np.ndarray, *, coverage: float = 0.8,
                         band: int = 3, size_ratio: float = 3.0) -> np.ndarray:
    """Drop the blobs of ``H`` that coincide with a wrinkle blob (section 5.3).

    A hair blob and a wrinkle blob coincide when at least ``coverage`` of the hair blob lies on
    that wrinkle blob (dilated by one pixel) *and* the wrinkle blob is not much larger than the
    hair blob's band (its pixels times ``2 band + 1``, the area of a furrow's mask around its
    centre line): a wrinkle map that marks a whole cheek or brow as adjusted must not erase the
    beard or the eyebrow lying in it.

    Parameters
    ----------
    hair : (h, w) bool
    wrinkles : (h, w) bool
        Wrinkle map at the same resolution.
    coverage : float
    band : int
        Half-width in pixels of a wrinkle's mask around its line.
    size_ratio : float
        A wrinkle blob larger than this times the hair blob's band is an area, not that hair.

    Returns
    -------
    (h, w) bool
    """
    if not wrinkles.any() or not hair.any():
        return hair
    wr = cv2.dilate(wrinkles.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    lab_w = label(wr, connectivity=2)
    w_area = np.bincount(lab_w.ravel())
    lab = label(hair, connectivity=2)
    total = np.bincount(lab.ravel())
    # The wrinkle blob under most of each hair blob, and how much of the hair blob it holds.
    on = lab_w[hair] > 0
    pairs = np.stack([lab[hair][on], lab_w[hair][on]], axis=1)
    drop = np.zeros(total.size, bool)
    if pairs.size:
        uniq, count = np.unique(pairs, axis=0, return_counts=True)
        best = np.zeros(total.size, np.int64)
        held = np.zeros(total.size, np.int64)
        order = np.argsort(count, kind="stable")
        best[uniq[order, 0]] = uniq[order, 1]  # the largest count is written last
        held[uniq[order, 0]] = count[order]
        drop = (held >= coverage * total) & (w_area[best] <= size_ratio * (2 * band + 1) * total)
    drop[0] = False
    return hair & ~drop[lab]
