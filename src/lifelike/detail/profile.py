"""Furrow profiles along detected centre lines: the default method's depth model.

Beyond the thesis: DT (Eq. (2.8)) is defined only on the detected pixels and is not the shape of a
furrow. Here each wrinkle ``k`` is a valley along its centre line (the ridge of the line energy,
:func:`lifelike.detail.detect.line_ridges`)::

    dz(x) = d_k(t) exp(-D_k(x)^2 / (2 s_k^2))

with ``D_k`` the distance to the centre line, ``t`` the position along it of the nearest centre
pixel and ``d_k(t) >= 0`` (wrinkles sink). A furrow is deepest in its middle and fades at its ends,
so the depth is not one number: the centre line is cut into segments of about ``segment`` pixels,
each segment's depth is solved by the vectorised Gauss-Newton of
:func:`lifelike.detail.thesis.wrinkle_depths` (Eq. (2.10) with the normals of the displaced
surface), and ``d_k(t)`` interpolates them linearly. The width ``s_k`` is one per wrinkle, the rung
of a small ladder that lowers its energy most. A few numbers per wrinkle cannot turn albedo
gradients into drifting relief, which a free per-pixel solve over a wide band does (docs/design/detail.md, "Default method").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from lifelike.detail._shading import masked_gradient, shade_gradients, shade_jacobian

__all__ = ["ProfileFit", "fit_profiles", "segment_ridges"]


@dataclass(frozen=True)
class ProfileFit:
    """The fitted valley profiles of :func:`fit_profiles` (K wrinkles, working-grid pixels).

    Attributes
    ----------
    dz : (h, w) float64
        The relief of the kept wrinkles (0 elsewhere).
    owner : (h, w) int64
        Wrinkle of each pixel of the profiles' support, -1 elsewhere.
    centre : (h, w) int64
        Wrinkle of each pixel of the fitted (possibly shifted) centre lines, -1 elsewhere.
    depths, widths, gains, energies : (K,) float64
        Largest ``d_k`` (pixels), ``s_k`` (pixels), the energy gain of each wrinkle and the
        energy of its support at ``dz = 0`` (``gains / energies`` is its relative gain).
    shifts : (K,) float64
        How far each centre line was moved across itself (pixels).
    shade : (h, w) float64
        The albedo factor ``1 + a`` the depths were solved with (1 off the kept profiles).
    kept : (K,) bool
        Wrinkles whose relief is in ``dz``.
    """

    dz: np.ndarray
    owner: np.ndarray
    centre: np.ndarray
    depths: np.ndarray
    widths: np.ndarray
    gains: np.ndarray
    energies: np.ndarray
    shifts: np.ndarray
    shade: np.ndarray
    kept: np.ndarray


def segment_ridges(ridges: np.ndarray, segment: float = np.inf):
    """Cut every centre line into segments of about ``segment`` pixels along its main axis.

    Parameters
    ----------
    ridges : (h, w) int
        Wrinkle index per centre-line pixel (0..K-1), -1 elsewhere.
    segment : float
        Target segment length (pixels); a line shorter than 1.5 segments stays whole.

    Returns
    -------
    segments : (h, w) int64
        Segment index per centre-line pixel (0..S-1, in the order of the wrinkles), -1 elsewhere.
    owner : (S,) int64
        The wrinkle of each segment (non-decreasing).
    position : (h, w) float64
        Position of each centre-line pixel along its line's main axis (pixels from its start).
    centres : (S,) float64
        Position of each segment's middle.
    normals : (K, 2) float64
        Unit ``(x, y)`` direction across each line (its main axis turned by 90 degrees).
    """
    segments = np.full(ridges.shape, -1, np.int64)
    position = np.zeros(ridges.shape)
    owner, centres = [], []
    k_count = int(ridges.max()) + 1 if ridges.size and ridges.max() >= 0 else 0
    normals = np.tile([0.0, 1.0], (k_count, 1))
    for k, sl in enumerate(ndi.find_objects(ridges + 1, max_label=k_count)):
        if sl is None:
            continue
        rr, cc = np.nonzero(ridges[sl] == k)
        pts = np.column_stack([cc, rr]).astype(float)
        centred = pts - pts.mean(axis=0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0] if len(pts) > 1 else np.array([1.0, 0.0])
        normals[k] = (-axis[1], axis[0])
        t = centred @ axis
        t -= t.min()
        length = float(t.max()) + 1.0
        n = max(1, int(round(length / segment)))
        idx = np.minimum((t / length * n).astype(int), n - 1)
        segments[sl][rr, cc] = len(owner) + idx
        position[sl][rr, cc] = t
        owner.extend([k] * n)
        centres.extend((np.arange(n) + 0.5) * length / n)
    return segments, np.asarray(owner, np.int64), position, np.asarray(centres, float), normals


def _shift_lines(segments: np.ndarray, position: np.ndarray, owner: np.ndarray, normals: np.ndarray,
                 shift: np.ndarray):
    """The centre lines moved across themselves: wrinkle ``k`` by ``shift[k]`` pixels along its normal."""
    rr, cc = np.nonzero(segments >= 0)
    seg = segments[rr, cc]
    k = owner[seg]
    h, w = segments.shape
    nr = np.clip(np.rint(rr + shift[k] * normals[k, 1]).astype(int), 0, h - 1)
    nc = np.clip(np.rint(cc + shift[k] * normals[k, 0]).astype(int), 0, w - 1)
    out = np.full(segments.shape, -1, np.int64)
    pos = np.zeros(position.shape)
    out[nr, nc] = seg
    pos[nr, nc] = position[rr, cc]
    return out, pos


def fit_profiles(pixels: np.ndarray, albedo: np.ndarray, p0: np.ndarray, q0: np.ndarray, coefficients: np.ndarray,
                 ridges: np.ndarray, region: np.ndarray, *, widths: tuple[float, ...], reach: float = 3.0,
                 iterations: int = 4, max_depth: float | None = None, aspect: float = 1.0,
                 segment: float | None = None, min_gain: float = 0.0,
                 shifts: tuple[float, ...] = (-1.0, -0.5, 0.5, 1.0), max_offset: float = 0.3,
                 relief_region: np.ndarray | None = None) -> ProfileFit:
    """Depth along, width and position of every wrinkle's valley profile.

    Parameters
    ----------
    pixels, albedo, p0, q0, coefficients
        The photo, its albedo, the coarse gradients and the light, as in
        :func:`lifelike.detail.thesis.wrinkle_depths`.
    ridges : (h, w) int
        Wrinkle index of each centre-line pixel (0..K-1), -1 elsewhere.
    region : (h, w) bool
        Where relief may be.
    widths : tuple of float
        Candidate profile widths ``s`` (pixels).
    reach : float
        The profile extends to ``reach * s`` from the centre line.
    max_depth : float, optional
        Largest depth (pixels).
    aspect : float
        Largest depth / width of a profile (skin folds, not cuts: steeper fits are clamped).
    segment : float, optional
        Length (pixels) of the pieces of centre line that get their own depth; one depth per
        wrinkle when not given.
    min_gain : float
        A wrinkle whose depth lowers its pixels' energy by less than this fraction is dropped, as
        fitted and again as drawn (smoothed along and composed with its neighbours).
    shifts : tuple of float
        Once the width is chosen, the centre line is also tried moved across itself by these
        multiples of it (a detected line can sit on a wide furrow's flank); the best one is kept.
    max_offset : float
        Largest relative albedo offset ``|a|`` solved with each segment's depth (0: none).
    relief_region : (h, w) bool, optional
        Where the fitted relief is drawn (default ``region``): e.g. ``region`` with thin gaps
        closed, so hair strands across a fold do not punch holes in it.

    Returns
    -------
    ProfileFit
    """
    k_count = int(ridges.max()) + 1 if ridges.size and ridges.max() >= 0 else 0
    if k_count == 0:
        empty, none = np.zeros(0), np.full(region.shape, -1, np.int64)
        return ProfileFit(np.zeros(region.shape), none, none, empty, empty, empty, empty, empty,
                          np.ones(region.shape), empty > 0)
    segs, seg_owner, position, centres, normals = segment_ridges(ridges, np.inf if segment is None else segment)
    solver = _SegmentSolver(pixels, albedo, p0, q0, coefficients, region, seg_owner, k_count, reach=reach,
                            iterations=iterations, max_depth=max_depth, aspect=aspect, max_offset=max_offset)
    best = _search_widths_and_shifts(solver, segs, position, normals, widths, shifts)
    segs, position = _shift_lines(segs, position, seg_owner, normals, best.shift)
    ok = (best.gain > 0) & (best.gain >= min_gain * best.energy)
    first = np.searchsorted(seg_owner, np.arange(k_count + 1))
    seg_depth = best.seg_depth if segment is None else _smooth_along(best.seg_depth, first)
    best_depth = np.zeros(k_count)
    np.maximum.at(best_depth, seg_owner, seg_depth)
    centre = np.where(segs >= 0, np.append(seg_owner, -1)[segs], -1)
    dist, (ri, ci) = ndi.distance_transform_edt(segs < 0, return_indices=True)
    near_seg = segs[ri, ci]
    owner = np.where((dist <= reach * max(widths)) & region, centre[ri, ci], -1)
    drawn = ok & (best_depth > 0)
    draw = region if relief_region is None else relief_region

    def compose(drawn):
        dz = _compose_relief(centre, position, centres, seg_depth, first, best.width, drawn, reach)
        dz[~draw] = 0.0
        inside = np.append(drawn, False)[owner] & (dist <= reach * np.append(best.width, 0.0)[owner])
        return dz, inside, np.where(inside, 1.0 + np.append(best.seg_offset, 0.0)[near_seg], 1.0)
    dz, inside, shade = compose(drawn)
    gain = _composed_gains(pixels, albedo, p0, q0, coefficients, dz, shade, np.where(inside, owner, -1), k_count)
    held = gain >= min_gain * best.energy
    if np.any(drawn & ~held):  # smoothed along, composed with its neighbours, it no longer explains its pixels
        ok &= held
        drawn &= held
        dz, inside, shade = compose(drawn)
    return ProfileFit(dz=dz, owner=owner, centre=centre, depths=best_depth, widths=best.width, gains=best.gain,
                      energies=best.energy, shifts=best.shift, shade=shade, kept=ok)


@dataclass(frozen=True)
class _SegmentSolver:
    """The depth and albedo offset of every segment's profile for given centre lines and widths."""

    pixels: np.ndarray
    albedo: np.ndarray
    p0: np.ndarray
    q0: np.ndarray
    coefficients: np.ndarray
    region: np.ndarray
    seg_owner: np.ndarray
    k_count: int
    reach: float
    iterations: int
    max_depth: float | None
    aspect: float
    max_offset: float

    def fit(self, lines: tuple[np.ndarray, np.ndarray], width_k: np.ndarray):
        """Per segment depth and offset, per wrinkle gain and energy, of the profiles of ``width_k``
        (K,) around centre lines given by :func:`_nearest`."""
        seg_owner, k_count = self.seg_owner, self.k_count
        dist, near = lines
        s_px = width_k[seg_owner][near]
        support = np.where((dist <= self.reach * s_px) & self.region, near, -1)
        limit = np.minimum(np.inf if self.max_depth is None else self.max_depth, self.aspect * width_k)
        d, gain, e0, off = _depth_and_shade(self.pixels, self.albedo, self.p0, self.q0, self.coefficients, support,
                                            np.exp(-0.5 * (dist / s_px) ** 2), self.region, seg_owner.size,
                                            iterations=self.iterations, max_depth=limit[seg_owner],
                                            max_offset=self.max_offset)
        return d, off, np.bincount(seg_owner, gain, minlength=k_count), np.bincount(seg_owner, e0, minlength=k_count)


def _nearest(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of every pixel to the nearest centre-line pixel, and that pixel's segment."""
    dist, (ri, ci) = ndi.distance_transform_edt(lines < 0, return_indices=True)
    return dist, lines[ri, ci]


@dataclass(frozen=True)
class _BestProfiles:
    """Per wrinkle (K,): the best gain, its support's energy, width and shift; per segment (S,): depth, offset."""

    gain: np.ndarray
    energy: np.ndarray
    width: np.ndarray
    shift: np.ndarray
    seg_depth: np.ndarray
    seg_offset: np.ndarray


def _search_widths_and_shifts(solver: _SegmentSolver, segs: np.ndarray, position: np.ndarray, normals: np.ndarray,
                              widths: tuple[float, ...], shifts: tuple[float, ...]) -> _BestProfiles:
    """Each wrinkle's width, the rung of ``widths`` that gains most, then its centre line moved
    across itself by ``shifts`` times that width where that gains more."""
    k_count, seg_owner = solver.k_count, solver.seg_owner
    best = _BestProfiles(gain=np.full(k_count, -np.inf), energy=np.zeros(k_count), width=np.zeros(k_count),
                         shift=np.zeros(k_count), seg_depth=np.zeros(seg_owner.size),
                         seg_offset=np.zeros(seg_owner.size))

    def take(better, d, off, g_k, e_k):
        best.gain[better], best.energy[better] = g_k[better], e_k[better]
        best.seg_depth[:] = np.where(better[seg_owner], d, best.seg_depth)
        best.seg_offset[:] = np.where(better[seg_owner], off, best.seg_offset)

    at_segs = _nearest(segs)
    for s in widths:
        d, off, g_k, e_k = solver.fit(at_segs, np.full(k_count, s))
        better = g_k > best.gain
        best.width[better] = s
        take(better, d, off, g_k, e_k)
    for f in shifts:
        moved, _ = _shift_lines(segs, position, seg_owner, normals, f * best.width)
        d, off, g_k, e_k = solver.fit(_nearest(moved), best.width)
        better = g_k > best.gain
        best.shift[better] = f * best.width[better]
        take(better, d, off, g_k, e_k)
    return best


def _composed_gains(pixels, albedo, p0, q0, coefficients, dz, shade, owner, count) -> np.ndarray:
    """Per wrinkle, the Eq. (2.10) energy its pixels (``owner``) lose from the relief as drawn (``dz``, its
    depths smoothed along the line and composed with its neighbours'), the albedo offsets ``shade`` in both."""
    sel = owner >= 0
    gx, gy = masked_gradient(dz, np.ones(dz.shape, bool))
    img, rho = pixels[sel], albedo[sel] * shade[sel][:, None]
    e0 = np.sum((img - rho * shade_gradients(p0[sel], q0[sel], coefficients)) ** 2, axis=1)
    e1 = np.sum((img - rho * shade_gradients(p0[sel] + gx[sel], q0[sel] + gy[sel], coefficients)) ** 2, axis=1)
    return np.bincount(owner[sel], e0 - e1, minlength=count)


def _compose_relief(centre: np.ndarray, position: np.ndarray, centres: np.ndarray, seg_depth: np.ndarray,
                    first: np.ndarray, width: np.ndarray, drawn: np.ndarray, reach: float) -> np.ndarray:
    """The relief of the ``drawn`` wrinkles, composed by their maximum.

    Each profile comes from its own distance map, so two neighbouring wrinkles never leave a seam
    (a jump of the relief where their supports meet).
    """
    dz = np.zeros(centre.shape)
    h, w = centre.shape
    for k in np.flatnonzero(drawn):
        rows, cols = np.nonzero(centre == k)
        if rows.size == 0:  # its centre pixels were all taken by a neighbour's segments
            continue
        m = int(np.ceil(reach * width[k])) + 1
        r0, r1 = max(rows.min() - m, 0), min(rows.max() + m + 1, h)
        c0, c1 = max(cols.min() - m, 0), min(cols.max() + m + 1, w)
        d_k, (ai, aj) = ndi.distance_transform_edt(centre[r0:r1, c0:c1] != k, return_indices=True)
        sk = slice(first[k], first[k + 1])
        along = np.interp(position[r0:r1, c0:c1], centres[sk], seg_depth[sk])
        prof = along[ai, aj] * np.exp(-0.5 * (d_k / width[k]) ** 2)
        prof[d_k > reach * width[k]] = 0.0
        np.maximum(dz[r0:r1, c0:c1], prof, out=dz[r0:r1, c0:c1])
    return dz


def _smooth_along(values: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Median of each segment's depth and its two neighbours on the same wrinkle (a segment the
    light barely sees, or a freckle on it, must not make a pit or a spike along the furrow)."""
    out = values.copy()
    for a, b in zip(first[:-1], first[1:]):
        if b - a >= 3:
            v = np.concatenate([values[a:a + 1], values[a:b], values[b - 1:b]])
            out[a:b] = np.median(np.stack([v[:-2], v[1:-1], v[2:]]), axis=0)
    return out


def _depth_and_shade(pixels, albedo, p0, q0, coefficients, labels, basis, region, count, *, iterations, max_depth,
                     rim: bool = True, max_offset: float = 0.3):
    """Per label ``k``: depth ``d_k`` of ``dz = d_k basis`` and a brightness offset ``a_k`` of the
    albedo (``rho (1 + a_k)``), by a vectorised 2x2 Gauss-Newton on Eq. (2.10).

    The offset takes what is even and smooth in the residual (an albedo estimate a few percent off
    over a crowded forehead); without it a wide, deep valley "explains" such a darkening. The gain
    is counted against the best offset alone (``d = 0``), so only what the depth explains counts.

    Returns
    -------
    depths, gains, energies, offsets : (count,) float64
        ``d_k``, energy at ``(0, a_k^0)`` minus at ``(d_k, a_k)``, the energy at ``(0, 0)`` and ``a_k``.
    """
    # each label's pixels and (rim) their 8 neighbours, whose normals it changes (where two labels touch, the larger)
    owner = np.where(labels >= 0, labels, ndi.grey_dilation(labels, size=(3, 3)) if rim else -1)
    owner = np.where(region, owner, -1)
    sel = owner >= 0
    own = owner[sel]
    bx, by = masked_gradient(np.where(labels >= 0, basis, 0.0), region)
    img, rho = pixels[sel], albedo[sel]
    p0s, q0s, bxs, bys = p0[sel], q0[sel], bx[sel], by[sel]
    s0 = shade_gradients(p0s, q0s, coefficients)
    sums = lambda v: np.bincount(own, v, minlength=count)

    def energy(d, a):
        s = shade_gradients(p0s + d[own] * bxs, q0s + d[own] * bys, coefficients)
        return sums(np.sum((img - rho * (1 + a[own, None]) * s) ** 2, axis=1))

    e00 = sums(np.sum((img - rho * s0) ** 2, axis=1))
    ja = rho * s0
    a = np.clip(sums(np.sum(ja * (img - ja), axis=1)) / np.maximum(sums(np.sum(ja * ja, axis=1)), 1e-12),
                -max_offset, max_offset)
    d = np.zeros(count)
    e_ref = energy(d, a)
    e_d = e_ref
    for _ in range(iterations):
        s, s_p, s_q = shade_jacobian(p0s + d[own] * bxs, q0s + d[own] * bys, coefficients)
        g = (1 + a[own, None]) * rho
        r = img - g * s
        jd = g * (s_p * bxs[:, None] + s_q * bys[:, None])
        ja = rho * s
        m_dd, m_da, m_aa = (sums(np.sum(u * v, axis=1)) for u, v in ((jd, jd), (jd, ja), (ja, ja)))
        b_d, b_a = sums(np.sum(jd * r, axis=1)), sums(np.sum(ja * r, axis=1))
        m_dd, m_aa = m_dd * (1 + 1e-6) + 1e-12, m_aa * (1 + 1e-6) + 1e-12
        det = m_dd * m_aa - m_da * m_da
        step_d = (m_aa * b_d - m_da * b_a) / det
        step_a = (m_dd * b_a - m_da * b_d) / det
        trial_d = np.clip(d + step_d, 0.0, max_depth)
        trial_a = np.clip(a + step_a, -max_offset, max_offset)
        e_t = energy(trial_d, trial_a)
        better = e_t < e_d
        d, a, e_d = np.where(better, trial_d, d), np.where(better, trial_a, a), np.where(better, e_t, e_d)
        if not better.any():
            break
    return d, e_ref - e_d, e00, a
