"""Eyelashes, sections 3.6.5 and 3.7: roots that slide along the eyelid spline inside the fit, and
full lash rows grown from lash statistics where the photo shows few lashes.

* :class:`EyelidSplines`: the four lid margins (upper and lower of each eye) as curves ``c(t)``
  through the MediaPipe lid landmarks, ``t`` in [0, 1] the fraction of the lid's arc length from
  the inner to the outer corner, with the surface's depth and normal along them.
* :func:`fit_lashes`: Eq. (3.10) per lid line (the thesis's 4 eyelash groups), with each lash's
  root ``p = c(t)`` and ``t`` a parameter of the optimisation next to its azimuth and length, and a
  curl shared by the line ("we force the detected roots to move along the spline formed by the
  eyelid landmarks"). The observed hair is the trace with the root ``c(t)`` put in front of it: a
  trace whose base is hidden by the lid is best explained by the root where its own extension
  meets the lid, not by the lid point nearest to where the trace starts.
* :func:`lash_rows`: a photo at 1 MP shows a handful of lashes where a lid carries about 100-150
  (upper) and 50-80 (lower). Each lid gets a full row from a template of lash statistics: roots
  spread over the lid (none at the inner corner), lengths peaking a little lateral of the middle,
  directions fanning toward the outer corner, a curl away from the eye. Where lashes were
  detected, the row takes their median orientation, length and curl, shrunk toward the template
  by ``n / (n + prior_weight)``.

Lashes are modelled without a coil (``r = 0``): their curve is the signed gravity-like term of
Eq. (3.9) (``g < 0`` curls an upper lash upward).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.interpolate import make_interp_spline

from lifelike.face.landmarks import LEFT_LOWER_EYELID, LEFT_UPPER_EYELID, RIGHT_LOWER_EYELID, RIGHT_UPPER_EYELID
from lifelike.types import Landmarks
from lifelike.vectors import unit_rows

from .fitting import StrandParameters, initial_azimuth, project_strands
from .realism import StrandSet
from .solver import batched_lm, resample_arclength, strand_energy_residuals
from .strand_model import SEGMENTS, growth_direction, tangent_basis
from .zones import EYELASH, face_axes

__all__ = ["LID_NAMES", "UPPER_SPAN", "LOWER_SPAN", "EyelidSplines", "eyelid_splines", "eyelid_splines_from_curves",
           "assign_lids", "fit_lashes", "lash_template", "agrees_with_template", "lash_rows"]

log = logging.getLogger(__name__)

#: Lid order of :class:`EyelidSplines` (index ``2 * eye + upper``; eye 0 is the subject's right).
LID_NAMES = ("right lower", "right upper", "left lower", "left upper")
#: Parts of the lid (in ``t``) that carry lashes: none at the inner corner (the lacrimal part).
UPPER_SPAN = (0.12, 0.98)
LOWER_SPAN = (0.22, 0.95)

Sampler = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class EyelidSplines:
    """Eyelid margins ``c_j(t)`` sampled densely, ``t`` = fraction of arc length from the inner corner.

    Attributes
    ----------
    xy : (L, Q, 2) float64
        Samples in photo pixels, equally spaced in arc length.
    points : (L, Q, 3) float64
        ``(x, y, depth)`` on the face surface.
    normals : (L, Q, 3) float64
        Unit base axis ``N`` of the lashes' growth direction (:func:`growth_direction`): the
        face's forward direction (the coarse surface's normals at the lid margin follow the eye's
        concavity and would point lower lashes up into the eye), or the skin normal.
    outward : (L, Q, 2) float64
        Unit image-plane normal of the lid pointing away from the eye (up for an upper lid).
    upper : (L,) bool
    valid : (L,) bool
        False where the surface does not cover the lid or the lid is degenerate (under 2 px).
    """

    xy: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    outward: np.ndarray
    upper: np.ndarray
    valid: np.ndarray

    @property
    def n_lids(self) -> int:
        return int(self.xy.shape[0])

    @property
    def eye_width(self) -> np.ndarray:
        """``(L,)`` distance between the lid's corners on the surface, pixels."""
        return np.linalg.norm(self.points[:, -1] - self.points[:, 0], axis=1)

    def _lerp(self, table: np.ndarray, lid, t) -> np.ndarray:
        q = table.shape[1]
        f = np.clip(np.asarray(t, float), 0.0, 1.0) * (q - 1)
        i = np.minimum(f.astype(np.int64), q - 2)
        w = (f - i)[..., None]
        lid = np.asarray(lid, np.int64)
        return table[lid, i] * (1.0 - w) + table[lid, i + 1] * w

    def at(self, lid, t) -> tuple[np.ndarray, np.ndarray]:
        """Root ``c_lid(t)`` on the surface ``(n, 3)`` and its unit normal ``(n, 3)``."""
        return self._lerp(self.points, lid, t), unit_rows(self._lerp(self.normals, lid, t))

    def outward_at(self, lid, t) -> np.ndarray:
        """``(n, 2)`` unit lid normal pointing away from the eye."""
        return unit_rows(self._lerp(self.outward, lid, t))

    def tangent_at(self, lid, t) -> np.ndarray:
        """``(n, 2)`` unit lid direction toward the outer corner."""
        return unit_rows(self._lerp(np.gradient(self.xy, axis=1), lid, t))

    def closest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest point of the valid lids to each of ``xy (n, 2)``: lid ``(n,)``, ``t (n,)``, distance ``(n,)``."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        lids = np.nonzero(self.valid)[0]
        n, q = xy.shape[0], self.xy.shape[1]
        if n == 0 or lids.size == 0:
            return np.zeros(n, np.int64), np.zeros(n), np.full(n, np.inf)
        a = self.xy[lids, :-1].reshape(-1, 2)
        ab = self.xy[lids, 1:].reshape(-1, 2) - a
        f = np.clip(np.einsum("nsk,sk->ns", xy[:, None] - a[None], ab) / np.maximum(np.sum(ab * ab, axis=1), 1e-12),
                    0.0, 1.0)
        dist = np.linalg.norm(a[None] + f[..., None] * ab[None] - xy[:, None], axis=2)
        j = np.argmin(dist, axis=1)
        seg = j % (q - 1)
        return lids[j // (q - 1)], (seg + f[np.arange(n), j]) / (q - 1), dist[np.arange(n), j]


def eyelid_splines_from_curves(curves: Sequence[np.ndarray], upper: Sequence[bool], sampler: Sampler, *,
                               down=(0.0, 1.0), forward=None, samples: int = 129) -> EyelidSplines:
    """Lid splines through margin points.

    Parameters
    ----------
    curves : sequence of (n_i, 2) float
        Points of each lid margin from the inner to the outer corner, photo pixels.
    upper : sequence of bool
        Which curves are upper lids (their outward normal points against ``down``).
    sampler : callable
        ``(n, 2)`` photo xy -> ``(roots (n, 3), normals (n, 3), ok (n,))``, e.g.
        :class:`lifelike.hair.attach.SurfaceSampler`.
    down : (2,) float
        The face's downward image direction.
    forward : (3,) float, optional
        The face's forward direction, used as every sample's ``N``; default: the skin normals.
    samples : int
        ``Q``, samples per lid.
    """
    down = unit_rows(np.asarray(down, float))
    out = {k: [] for k in ("xy", "points", "normals", "outward", "valid")}
    for curve, up in zip(curves, upper):
        c = np.asarray(curve, float)
        u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
        ok_len = u[-1] > 2.0 and np.all(np.diff(u) > 1e-9)
        if ok_len:
            spline = make_interp_spline(u / u[-1], c, k=min(3, c.shape[0] - 1))
            xy = resample_arclength(spline(np.linspace(0.0, 1.0, 4 * samples))[None], samples)[0]
        else:
            xy = np.repeat(c[:1], samples, axis=0)
        pts, nrm, ok = sampler(xy)
        if forward is not None:
            nrm = np.tile(unit_rows(np.asarray(forward, float)), (samples, 1))
        tangent = unit_rows(np.gradient(xy, axis=0))
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
        sign = np.where((normal @ down < 0) == bool(up), 1.0, -1.0)
        out["xy"].append(xy)
        out["points"].append(pts)
        out["normals"].append(nrm)
        out["outward"].append(normal * sign[:, None])
        out["valid"].append(bool(ok_len and np.all(ok)))
    return EyelidSplines(xy=np.stack(out["xy"]), points=np.stack(out["points"]), normals=np.stack(out["normals"]),
                         outward=np.stack(out["outward"]), upper=np.asarray(upper, bool), valid=np.array(out["valid"]))


def eyelid_splines(landmarks: Landmarks, sampler: Sampler, *, samples: int = 129) -> EyelidSplines:
    """The four lids of :data:`LID_NAMES` from the MediaPipe lid contours (outer-to-inner, reversed here).

    The lashes' base axis is the face's forward direction: the least-variance axis of the 468 face
    landmarks (the face is a shallow shell; on MediaPipe's canonical face this axis is within 4
    degrees of straight ahead), turned toward the camera.
    """
    pts = landmarks.points[:, :2]
    _, down = face_axes(pts)
    shell = landmarks.points[:468] - landmarks.points[:468].mean(axis=0)
    forward = np.linalg.eigh(shell.T @ shell)[1][:, 0]
    forward = forward if forward[2] <= 0 else -forward
    curves = [pts[c[::-1]] for c in (RIGHT_LOWER_EYELID, RIGHT_UPPER_EYELID, LEFT_LOWER_EYELID, LEFT_UPPER_EYELID)]
    return eyelid_splines_from_curves(curves, (False, True, False, True), sampler, down=down, forward=forward,
                                      samples=samples)


def assign_lids(lids: EyelidSplines, traces: Sequence[np.ndarray], *, min_angle_deg: float = 35.0):
    """Lid and initial ``t`` of each eyelash trace (the lid point nearest its root), and which are lashes.

    A trace within ``min_angle_deg`` of the lid's direction is the lid's edge or crease, and one
    running into the eye is not a lash either: both are dropped.

    Returns
    -------
    lid : (T,) int64
    t0 : (T,) float64
    keep : (T,) bool
    """
    if not len(traces):
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool)
    roots = np.array([p[0] for p in traces])
    lid, t0, dist = lids.closest(roots)
    chord = unit_rows(np.array([p[-1] - p[0] for p in traces]))
    along = np.abs(np.sum(chord * lids.tangent_at(lid, t0), axis=1))
    away = np.sum(chord * lids.outward_at(lid, t0), axis=1) > 0
    keep = np.isfinite(dist) & (along < np.cos(np.deg2rad(min_angle_deg))) & away
    return lid, t0, keep


def _empty_parameters() -> StrandParameters:
    z = np.zeros(0)
    return StrandParameters(np.zeros((0, 3)), np.zeros((0, 3)), z, z, z, z, z, z, z)


def fit_lashes(observed: np.ndarray, lids: EyelidSplines, lid: np.ndarray, t0: np.ndarray, elevation,
               *, curl=(-0.6, 0.3), slide: float = 0.2, iterations: int = 20) -> tuple[StrandParameters, np.ndarray]:
    """Fit eyelashes per lid line with their roots sliding along the lid (section 3.6.5).

    Per line, minimise Eq. (3.10) ``E_len + E_ori + E_tip + E_cur`` over the line's shared curl
    ``g`` and every lash's ``(t, azimuth, l)``; the root is ``c(t)`` on the lid spline (depth and
    normal from the surface) and the observed hair is ``[c(t)] + trace``, both resampled by arc
    length.

    Parameters
    ----------
    observed : (T, K, 2) float
        Traced lashes root first (the end nearer the eye), ``K`` points equally spaced in arc length.
    lids : EyelidSplines
    lid : (T,) int
        Lid of each lash.
    t0 : (T,) float
        Initial root parameter (e.g. from :func:`assign_lids`).
    elevation : float or (T,) float
        Growth elevation above the skin, fixed (radians).
    curl : (2,) float
        Initial ``g`` of upper and lower lines.
    slide : float
        How far ``t`` may move from ``t0`` (fraction of the lid).
    iterations : int
        Levenberg-Marquardt steps.

    Returns
    -------
    params : StrandParameters
        ``radius = theta = 0``; ``gravity`` is the line's curl.
    t : (T,) float
        Fitted root parameters.
    """
    observed = np.asarray(observed, float)
    n, k = observed.shape[:2]
    if n == 0:
        return _empty_parameters(), np.zeros(0)
    lid = np.asarray(lid, np.int64)
    t0 = np.asarray(t0, float)
    elev = np.broadcast_to(np.asarray(elevation, float), (n,)).copy()
    lines, idx, wgt = _lid_lines(lid)
    b, m = idx.shape
    flat = idx.ravel()
    o_obs, o_lid, o_elev = observed[flat], lid[flat], elev[flat]
    x0, lower, upper = _lash_start(observed, lids, lid, t0, elev, lines, idx, curl, slide)

    def residuals(x):
        g = np.repeat(x[:, 0], m)
        t, az, ln = (x[:, 1 + j * m: 1 + (j + 1) * m].ravel() for j in range(3))
        root, nrm = lids.at(o_lid, t)
        model = resample_arclength(project_strands(root, nrm, az, o_elev, ln, 0.0, 0.0, g, SEGMENTS), k)
        seen = resample_arclength(np.concatenate([root[:, None, :2], o_obs], axis=1), k)
        return (strand_energy_residuals(model, seen).reshape(b, m, -1) * wgt[:, :, None]).reshape(b, -1)

    per = 5 + k
    colors, sparsity = _lash_sparsity(m, per)
    x, _ = batched_lm(residuals, x0, lower, upper, iterations=iterations, colors=colors, sparsity=sparsity)
    cost_each = np.sum(residuals(x).reshape(b, m, per) ** 2, axis=2)
    out = {name: np.zeros(n) for name in ("g", "t", "az", "l", "cost")}
    used = wgt > 0
    hair = idx[used]
    out["g"][hair] = np.repeat(x[:, :1], m, axis=1)[used]
    for j, name in enumerate(("t", "az", "l")):
        out[name][hair] = x[:, 1 + j * m: 1 + (j + 1) * m][used]
    out["cost"][hair] = cost_each[used]
    roots, normals = lids.at(lid, out["t"])
    log.debug("fitted %d lashes on %d lids, median root slide %.3g of the lid", n, b,
              float(np.median(np.abs(out["t"] - t0))))
    zero = np.zeros(n)
    return StrandParameters(roots=roots, normals=normals, azimuth=out["az"], elevation=elev, length=out["l"],
                            radius=zero, theta=zero.copy(), gravity=out["g"], cost=out["cost"]), out["t"]


def _lid_lines(lid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lid lines as a batch: the lids present ``(b,)``, each line's lashes ``(b, m) int64``
    (padded with lash 0) and their weights ``(b, m)`` (0 on the padding)."""
    lines = np.unique(lid)
    members = [np.nonzero(lid == v)[0] for v in lines]
    b, m = lines.size, max(mem.size for mem in members)
    idx = np.zeros((b, m), np.int64)
    wgt = np.zeros((b, m))
    for i, mem in enumerate(members):
        idx[i, : mem.size], wgt[i, : mem.size] = mem, 1.0
    return lines, idx, wgt


def _lash_start(observed, lids: EyelidSplines, lid, t0, elev, lines, idx, curl, slide):
    """Start ``x0`` and bounds ``(b, 1 + 3 m)`` of each line's ``[g, t..., azimuth..., l...]``."""
    b, m = idx.shape
    root0, nrm0 = lids.at(lid, t0)
    chord = observed[:, -1] - root0[:, :2]
    arc = np.sum(np.linalg.norm(np.diff(observed, axis=1), axis=2), axis=1) + np.linalg.norm(
        observed[:, 0] - root0[:, :2], axis=1)
    az0, fore = initial_azimuth(nrm0, elev, chord)
    l0 = np.minimum(np.clip(np.linalg.norm(chord, axis=1) / fore, 1e-3, None), 2.5 * arc + 1e-3)
    g0 = np.where(lids.upper[lines], curl[0], curl[1])
    x0 = np.concatenate([g0[:, None], t0[idx], az0[idx], l0[idx]], axis=1)
    lower = np.concatenate([np.full((b, 1), -4.0), np.maximum(t0[idx] - slide, 0.0), np.full((b, m), -4 * np.pi),
                            np.full((b, m), 1e-3)], axis=1)
    upper = np.concatenate([np.full((b, 1), 4.0), np.minimum(t0[idx] + slide, 1.0), np.full((b, m), 4 * np.pi),
                            2.5 * arc[idx] + 1e-3], axis=1)
    return x0, lower, upper


def _lash_sparsity(m: int, per: int) -> tuple[np.ndarray, np.ndarray]:
    """Column colours and Jacobian pattern of one line: the shared curl touches every residual,
    a lash's ``(t, azimuth, l)`` only its own ``per`` residuals."""
    colors = np.concatenate([[0], np.repeat([1, 2, 3], m)])
    sparsity = np.zeros((m * per, 1 + 3 * m), bool)
    sparsity[:, 0] = True
    for j in range(m):
        sparsity[j * per:(j + 1) * per, [1 + j, 1 + m + j, 1 + 2 * m + j]] = True
    return colors, sparsity


def _azimuth_of(normals: np.ndarray, image_dir: np.ndarray) -> np.ndarray:
    """Azimuth (see :func:`growth_direction`) of the tangent direction under the image direction ``(n, 2)``."""
    v = np.column_stack([image_dir, np.zeros(len(image_dir))])
    w = v - np.sum(v * normals, axis=1, keepdims=True) * normals
    t1, t2 = tangent_basis(normals)
    return np.arctan2(np.sum(w * t2, axis=1), np.sum(w * t1, axis=1))


def lash_template(lids: EyelidSplines, lid: np.ndarray, t: np.ndarray, *, length=(0.30, 0.12),
                  fan_deg: float = 45.0) -> tuple[np.ndarray, np.ndarray]:
    """Template lash at ``c_lid(t)``: image direction ``(n, 2)`` and 3D length ``(n,)`` in pixels.

    Over the lid's lash span (``s`` = 0 at its inner end, 1 at the outer corner) the length is
    ``length * eye width * (0.45 + 0.55 exp(-((s - 0.6) / 0.35)^2))`` (longest a little lateral of
    the middle, half as long at the ends; ``length`` = (upper, lower) in eye widths: about 9 and
    3.6 mm on a 30 mm eye) and the direction is the outward lid normal turned toward the outer
    corner by ``fan_deg * (s - 0.3)``.
    """
    lid = np.asarray(lid, np.int64)
    up = lids.upper[lid]
    a = np.where(up, UPPER_SPAN[0], LOWER_SPAN[0])
    z = np.where(up, UPPER_SPAN[1], LOWER_SPAN[1])
    s = np.clip((np.asarray(t, float) - a) / (z - a), 0.0, 1.0)
    size = np.where(up, length[0], length[1]) * lids.eye_width[lid]
    ln = size * (0.45 + 0.55 * np.exp(-(((s - 0.6) / 0.35) ** 2)))
    phi = np.deg2rad(fan_deg) * (s - 0.3)
    direction = np.cos(phi)[:, None] * lids.outward_at(lid, t) + np.sin(phi)[:, None] * lids.tangent_at(lid, t)
    return direction, ln


def agrees_with_template(lids: EyelidSplines, params: StrandParameters, lid, t, *, max_deg: float = 45.0,
                         fan_deg: float = 45.0) -> np.ndarray:
    """``(T,) bool``: fitted lashes whose image direction is within ``max_deg`` of the template's at their root.

    Traces that pass the lid-edge test of :func:`assign_lids` but run far from where lashes grow
    (a lid crease, a glasses frame) fail.
    """
    if params.roots.shape[0] == 0:
        return np.zeros(0, bool)
    d_t, _ = lash_template(lids, np.asarray(lid), np.asarray(t), fan_deg=fan_deg)
    seen = unit_rows(growth_direction(params.normals, params.azimuth, params.elevation)[:, :2])
    return np.sum(seen * d_t, axis=1) > np.cos(np.deg2rad(max_deg))


def lash_rows(lids: EyelidSplines, rng: np.random.Generator, *, elevation: float, width: float,
              counts=(120, 60), length=(0.30, 0.12), curl=(-0.6, 0.3), fan_deg: float = 45.0,
              fitted: StrandParameters | None = None, fitted_lid=None, fitted_t=None,
              prior_weight: float = 3.0, consistent_deg: float = 45.0, jitter_deg: float = 6.0,
              length_spread: float = 0.15) -> StrandSet:
    """A full row of lashes on every valid lid (section 3.7's template where detection is sparse).

    Parameters
    ----------
    lids : EyelidSplines
    rng : numpy.random.Generator
        Root positions (stratified along the lid) and per-lash variation.
    elevation : float
        Growth elevation above the skin (radians).
    width : float
        Root width ``w``, photo pixels.
    counts, length, curl : (2,) float
        (upper, lower): lashes per lid, template length in eye widths (:func:`lash_template`), ``g``.
    fan_deg : float
    fitted, fitted_lid, fitted_t : optional
        Detected lashes (:func:`fit_lashes`) and their lids and ``t``: each lid takes their median
        azimuth offset from the template, length ratio and curl (the lid's own lashes, else those
        of the lids of the same kind), weighted ``n / (n + prior_weight)`` against the template;
        each detected lash replaces the template lash nearest to it (the lid keeps its count).
    consistent_deg : float
        Detected lashes whose image direction is farther than this from the template's at their
        root inform nothing (lid creases and frame edges that passed the lid-edge test).
    jitter_deg, length_spread : float
        Per-lash direction (uniform degrees) and relative length variation.

    Returns
    -------
    StrandSet
        ``added`` True, region eyelash.
    """
    parts = []
    have = fitted is not None and fitted.roots.shape[0] > 0
    for lid in np.nonzero(lids.valid)[0]:
        up = bool(lids.upper[lid])
        count = int(counts[0] if up else counts[1])
        if count <= 0:
            continue
        a, z = UPPER_SPAN if up else LOWER_SPAN
        t = a + (z - a) * (np.arange(count) + rng.uniform(0.0, 1.0, count)) / count
        offset, scale, g = 0.0, 1.0, float(curl[0] if up else curl[1])
        if have:
            t, offset, scale, g = _row_from_detected(lids, lid, t, g, fitted, np.asarray(fitted_lid),
                                                     np.asarray(fitted_t), length=length, fan_deg=fan_deg,
                                                     prior_weight=prior_weight, consistent_deg=consistent_deg)
        k = t.size
        if k == 0:
            continue
        lid_k = np.full(k, lid)
        roots, normals = lids.at(lid_k, t)
        d2, ln = lash_template(lids, lid_k, t, length=length, fan_deg=fan_deg)
        az = _azimuth_of(normals, d2) + offset + np.deg2rad(jitter_deg) * rng.uniform(-1.0, 1.0, k)
        ln = ln * scale * (1.0 + length_spread * rng.uniform(-1.0, 1.0, k))
        direction = growth_direction(normals, az, np.full(k, elevation))
        zero = np.zeros(k)
        parts.append(StrandSet(roots=roots, normals=normals, direction=direction, length=ln, width=np.full(k, width),
                               radius=zero, theta=zero.copy(), gravity=np.full(k, g),
                               region=np.full(k, EYELASH, np.int64), added=np.ones(k, bool)))
        log.debug("lash row %s: %d lashes, azimuth offset %.1f deg, length x%.2f, curl %.2f", LID_NAMES[lid], k,
                  np.rad2deg(offset), scale, g)
    if not parts:
        z3 = np.zeros((0, 3))
        z = np.zeros(0)
        return StrandSet(z3, z3, z3, z, z, z, z, z, np.zeros(0, np.int64), np.zeros(0, bool))
    return StrandSet.concatenate(parts)


def _row_from_detected(lids: EyelidSplines, lid: int, t: np.ndarray, g: float, fitted: StrandParameters,
                       fitted_lid: np.ndarray, fitted_t: np.ndarray, *, length, fan_deg: float,
                       prior_weight: float, consistent_deg: float) -> tuple[np.ndarray, float, float, float]:
    """One lid's template row adapted to the detected lashes (see :func:`lash_rows`).

    Returns the template roots ``t`` less those the detected lashes on this lid take the place of,
    and the row's azimuth offset (radians), length scale and curl ``g``.
    """
    offset, scale = 0.0, 1.0
    mine = fitted_lid == lid
    for td in fitted_t[mine]:  # each detected lash takes the place of its nearest template one
        if t.size:
            t = np.delete(t, np.argmin(np.abs(t - td)))
    det = mine if mine.any() else lids.upper[fitted_lid] == bool(lids.upper[lid])
    d_t, l_t = lash_template(lids, fitted_lid, fitted_t, length=length, fan_deg=fan_deg)
    # A "lash" more than consistent_deg off the template is a crease or a frame: not evidence.
    det &= agrees_with_template(lids, fitted, fitted_lid, fitted_t, max_deg=consistent_deg, fan_deg=fan_deg)
    d_t, l_t = d_t[det], l_t[det]
    n_det = int(det.sum())
    if n_det:
        w = n_det / (n_det + prior_weight)
        delta = np.angle(np.exp(1j * (fitted.azimuth[det] - _azimuth_of(fitted.normals[det], d_t))))
        offset = float(np.clip(w * np.median(delta), -np.deg2rad(25), np.deg2rad(25)))
        scale = float(np.exp(np.clip(w * np.median(np.log(fitted.length[det] / l_t)), np.log(0.6),
                                     np.log(1.6))))
        g = float(np.clip(g + w * (np.median(fitted.gravity[det]) - g), -2.0, 2.0))
    return t, offset, scale, g
