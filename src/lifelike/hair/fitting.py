"""Fitting the strand model to 2D hairs, section 3.6: groups (k-means) and Eqs. (3.10)-(3.14).

Two fits share one energy (:func:`lifelike.hair.solver.strand_energy_residuals`):

* :func:`fit_strands` recovers every parameter of each strand on its own (the thesis's synthetic
  protocol, section 3.8), with several starts of the coil turn ``theta`` because the curl energy
  has one basin per coil count;
* :func:`fit_groups` fits the thesis's per-group parameters: the curl ``(r, theta)`` and gravity
  ``g`` are shared by a group, while each hair keeps its own azimuth and length (which the
  clustering made similar but not equal). Groups are solved as one batch, split into chunks that
  joblib runs in parallel; each group's answer is independent of the chunking (deterministic).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from joblib import Parallel, delayed
from threadpoolctl import threadpool_limits

from .solver import batched_lm, resample_arclength, strand_energy_residuals
from .strand_model import SEGMENTS, growth_direction, helix_frame, strand_points

__all__ = ["StrandParameters", "fit_strands", "fit_groups", "cluster_hairs", "initial_azimuth", "project_strands",
           "coil_turn_estimate"]

log = logging.getLogger(__name__)

_THETA_GRID = np.linspace(0.0, 1.5, 151)


def coil_turn_estimate(observed: np.ndarray) -> np.ndarray:
    """``|theta|`` of each strand from its index-sampled projection, by a linear scan.

    A projected strand is exactly ``x_i = x_0 + A t_i + B t_i^2 + C sin(theta i) +
    D (1 - cos(theta i))`` (the helix axis, the gravity parabola, and the coil seen through an
    orthographic camera), linear in ``A..D`` for a fixed ``theta``: the ``theta`` of the grid
    with the least linear-fit residual starts the non-linear fit (with both signs, which the
    linear model cannot tell apart), so it lands in the right one of the curl energy's many
    basins.

    Parameters
    ----------
    observed : (S, K, 2) float

    Returns
    -------
    (S,) float
    """
    s, k, _ = observed.shape
    i = np.arange(k, dtype=float)
    t = i / (k - 1)
    y = (observed - observed[:, :1]).transpose(1, 0, 2).reshape(k, -1)  # (K, 2S)
    best = np.full(s, np.inf)
    out = np.zeros(s)
    for th in _THETA_GRID[1:]:
        a = np.stack([t, t * t, np.sin(th * i), 1.0 - np.cos(th * i)], axis=1)
        q, _ = np.linalg.qr(a)
        res = y - q @ (q.T @ y)
        err = np.sum(res.reshape(k, s, 2) ** 2, axis=(0, 2))
        take = err < best * (1 - 1e-9)
        best[take], out[take] = err[take], th
    return out


@dataclass(frozen=True)
class StrandParameters:
    """Fitted parameters of ``S`` strands (Eq. (3.7)'s ``F(p, n, l, w, r, theta, g)``).

    Attributes
    ----------
    roots : (S, 3) float64
        ``p``, image space.
    normals : (S, 3) float64
        Skin normal ``N`` at each root.
    azimuth, elevation : (S,) float64
        Growth direction ``n`` around and above the skin (radians), see
        :func:`lifelike.hair.strand_model.growth_direction`.
    length, radius, theta, gravity : (S,) float64
        ``l`` (pixels), ``r`` (pixels), ``theta`` (radians per point), ``g``.
    cost : (S,) float64
        Final energy (3.10) of each strand, pixels squared.
    """

    roots: np.ndarray
    normals: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    length: np.ndarray
    radius: np.ndarray
    theta: np.ndarray
    gravity: np.ndarray
    cost: np.ndarray

    def points(self, segments: int = SEGMENTS) -> np.ndarray:
        """``(S, segments + 1, 3)`` strand points, Eq. (3.7)."""
        frames = helix_frame(growth_direction(self.normals, self.azimuth, self.elevation), self.normals)
        return strand_points(self.roots, frames, self.length, self.radius, self.theta, self.gravity,
                             segments=segments)


def project_strands(roots, normals, azimuth, elevation, length, radius, theta, gravity, segments):
    """``(S, segments + 1, 2)`` image-plane points of strands given by their parameters (Eq. 3.7)."""
    frames = helix_frame(growth_direction(normals, azimuth, elevation), normals)
    return strand_points(roots, frames, length, radius, theta, gravity, segments=segments)[..., :2]


def initial_azimuth(normals: np.ndarray, elevation: np.ndarray, chord: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth whose projected growth direction best matches the 2D root-to-tip ``chord``.

    Returns
    -------
    azimuth : (S,) float
    foreshortening : (S,) float
        Projected length of a unit growth direction at that azimuth.
    """
    grid = np.linspace(-np.pi, np.pi, 73)[:-1]
    s = normals.shape[0]
    n_grid = growth_direction(np.repeat(normals, grid.size, axis=0), np.tile(grid, s),
                              np.repeat(elevation, grid.size))[:, :2].reshape(s, grid.size, 2)
    c = chord / np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-12)
    nn = np.linalg.norm(n_grid, axis=2)
    score = np.einsum("sgk,sk->sg", n_grid, c) / np.maximum(nn, 1e-9)
    best = np.argmax(score, axis=1)
    return grid[best], np.maximum(nn[np.arange(s), best], 1e-3)


def _coil_amplitude(observed: np.ndarray, chord: np.ndarray) -> np.ndarray:
    """Start value of the coil radius ``r`` ``(S,)``: half the spread of the observed points
    across the chord (the largest perpendicular excursion either side)."""
    u = chord / np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-12)
    d = observed - observed[:, :1]
    perp = d[..., 0] * u[:, None, 1] - d[..., 1] * u[:, None, 0]
    return 0.5 * (perp.max(axis=1) - perp.min(axis=1))


def fit_strands(observed: np.ndarray, roots: np.ndarray, normals: np.ndarray, elevation,
                *, correspondence: str = "index", max_radius: float | None = None,
                iterations: int = 40, along: float = 1.0) -> StrandParameters:
    """Recover ``(azimuth, l, r, theta, g)`` of each strand from its projected points.

    Parameters
    ----------
    observed : (S, K, 2) float
        Projected points root first; with ``correspondence="index"`` point ``i`` is the model's
        ``i``-th point (``K = s + 1``), with ``"arclength"`` they are equally spaced in 2D arc
        length (a traced hair).
    roots, normals : (S, 3) float
        Root positions and unit skin normals (from the mesh).
    elevation : (S,) float or float
        Growth elevation above the skin, kept fixed (``pi/2``: along the normal).
    correspondence : {"index", "arclength"}
    max_radius : float, optional
        Upper bound of ``r`` (default: half the 2D length).
    iterations : int
        Levenberg-Marquardt steps per start.
    along : float
        Weight of the along-chord profile next to Eq. (3.14)'s perpendicular one (see
        :func:`lifelike.hair.solver.strand_energy_residuals`).

    Returns
    -------
    StrandParameters
    """
    if correspondence not in ("index", "arclength"):
        raise ValueError(f"correspondence must be 'index' or 'arclength', not {correspondence!r}")
    observed = np.asarray(observed, float)
    roots = np.asarray(roots, float)
    normals = np.asarray(normals, float)
    s, k, _ = observed.shape
    segments = k - 1 if correspondence == "index" else SEGMENTS
    elev = np.broadcast_to(np.asarray(elevation, float), (s,)).copy()
    chord = observed[:, -1] - observed[:, 0]
    arc = np.sum(np.linalg.norm(np.diff(observed, axis=1), axis=2), axis=1)
    az0, fore = initial_azimuth(normals, elev, chord)
    l0 = np.clip(np.linalg.norm(chord, axis=1) / fore, 1e-3, None)
    l0 = np.minimum(l0, 4.0 * arc + 1e-3)
    r0 = _coil_amplitude(observed, chord)
    rmax = 0.5 * arc if max_radius is None else np.full(s, max_radius)

    turn = coil_turn_estimate(observed if correspondence == "index" else resample_arclength(observed, segments + 1))
    theta_starts = np.stack([turn, -turn], axis=1)
    if correspondence == "arclength":
        # Equal arc length only approximates equal model steps: also start from a straight hair.
        theta_starts = np.concatenate([theta_starts, np.full((s, 1), 0.02)], axis=1)
    starts = theta_starts.shape[1]
    rep = lambda a: np.repeat(a, starts, axis=0)  # noqa: E731
    r_roots, r_normals, r_elev, r_obs = rep(roots), rep(normals), rep(elev), rep(observed)
    x0 = np.stack([rep(az0), rep(l0), rep(np.minimum(r0, rmax)), theta_starts.ravel(),
                   np.zeros(s * starts)], axis=1)
    lower = np.stack([np.full(s * starts, -4 * np.pi), np.full(s * starts, 1e-4), np.zeros(s * starts),
                      np.full(s * starts, -np.pi / 2), np.zeros(s * starts)], axis=1)
    upper = np.stack([np.full(s * starts, 4 * np.pi), rep(8.0 * arc + 1e-3), rep(rmax + 1e-6),
                      np.full(s * starts, np.pi / 2), np.full(s * starts, 8.0)], axis=1)

    def residuals_of(sel):
        rr, rn, re, ro = r_roots[sel], r_normals[sel], r_elev[sel], r_obs[sel]

        def residuals(x):
            proj = project_strands(rr, rn, x[:, 0], re, x[:, 1], x[:, 2], x[:, 3], x[:, 4], segments)
            if correspondence == "arclength":
                proj = resample_arclength(proj, k)
            return strand_energy_residuals(proj, ro, along=along)
        return residuals

    # A few steps from every start pick each strand's basin; only the best start goes on.
    probe = min(iterations, 10)
    everything = np.arange(s * starts)
    x, cost = batched_lm(residuals_of(everything), x0, lower, upper, iterations=probe)
    best = np.argmin(cost.reshape(s, starts), axis=1) + np.arange(s) * starts
    x, cost = batched_lm(residuals_of(best), x[best], lower[best], upper[best], iterations=iterations - probe)
    return StrandParameters(roots=roots, normals=normals, azimuth=x[:, 0], elevation=elev, length=x[:, 1],
                            radius=x[:, 2], theta=x[:, 3], gravity=x[:, 4], cost=cost)


def cluster_hairs(features: np.ndarray, n_clusters: int, rng: np.random.Generator) -> np.ndarray:
    """k-means groups of hairs (section 3.6), deterministic for a given generator.

    Parameters
    ----------
    features : (T, d) float
        Already scaled features (position, orientation as ``cos 2a, sin 2a``, 2D length).
    n_clusters : int
        Wanted groups (fewer when there are fewer hairs).

    Returns
    -------
    (T,) int64
        Group of each hair, ``0..k-1``.
    """
    t = features.shape[0]
    k = int(min(max(n_clusters, 1), t))
    if t == 0:
        return np.zeros(0, np.int64)
    if k == 1:
        return np.zeros(t, np.int64)
    # imported here: scikit-learn's import (0.5-0.9 s) is most of the hair package's
    from sklearn.cluster import KMeans

    seed = int(rng.integers(0, 2**31 - 1))
    km = KMeans(n_clusters=k, n_init=1, random_state=seed, max_iter=100).fit(features)
    return km.labels_.astype(np.int64)


def _pick_members(members: np.ndarray, lengths: np.ndarray, m: int) -> np.ndarray:
    # Evenly spread over the group's hairs sorted by length: a fixed, order-independent choice.
    order = members[np.argsort(-lengths[members], kind="stable")]
    if order.size <= m:
        return order
    return order[np.round(np.linspace(0, order.size - 1, m)).astype(int)]


def _group_chunk(obs, roots, normals, elev, az0, l0, arc, groups_members, m, segments, iterations):
    """Fit shared ``(r, theta, g)`` of each group of a chunk, with per-hair azimuth and length."""
    g_count = len(groups_members)
    k = obs.shape[1]
    idx = np.zeros((g_count, m), np.int64)
    wgt = np.zeros((g_count, m))
    for gi, mem in enumerate(groups_members):
        idx[gi, : mem.size] = mem
        wgt[gi, : mem.size] = 1.0
    starts = np.array([0.05, 0.5])
    ns = starts.size
    idx_r = np.repeat(idx, ns, axis=0)
    w_r = np.repeat(wgt, ns, axis=0)
    flat = idx_r.ravel()
    o_obs, o_roots, o_norm, o_elev = obs[flat], roots[flat], normals[flat], elev[flat]
    arc_g = np.max(arc[idx] * wgt, axis=1)
    b = g_count * ns

    def residuals(x):
        r = np.repeat(x[:, 0], m)
        th = np.repeat(x[:, 1], m)
        gr = np.repeat(x[:, 2], m)
        az = x[:, 3: 3 + m].ravel()
        ln = x[:, 3 + m:].ravel()
        # Point-index correspondence here (exact for straight hairs, whose projection is evenly
        # spaced; the per-hair refit after it resamples by arc length).
        proj = project_strands(o_roots, o_norm, az, o_elev, ln, r, th, gr, k - 1)
        res = strand_energy_residuals(proj, o_obs).reshape(b, m, -1) * w_r[:, :, None]
        return res.reshape(b, -1)

    x0 = np.concatenate([np.zeros((b, 1)) + 0.02 * np.repeat(arc_g, ns)[:, None], np.tile(starts, g_count)[:, None],
                         np.zeros((b, 1)), az0[idx_r], l0[idx_r]], axis=1)
    big = np.repeat(arc_g, ns)
    lower = np.concatenate([np.zeros((b, 1)), np.full((b, 1), -np.pi / 2), np.zeros((b, 1)),
                            np.full((b, m), -4 * np.pi), np.full((b, m), 1e-3)], axis=1)
    upper = np.concatenate([0.25 * big[:, None] + 1e-6, np.full((b, 1), np.pi / 2), np.full((b, 1), 4.0),
                            np.full((b, m), 4 * np.pi), 2.5 * arc[idx_r] + 1e-3], axis=1)
    per = 5 + k  # residuals per hair
    colors = np.concatenate([[0, 1, 2], np.full(m, 3), np.full(m, 4)])
    sparsity = np.zeros((m * per, 3 + 2 * m), bool)
    sparsity[:, :3] = True
    for j in range(m):
        sparsity[j * per:(j + 1) * per, [3 + j, 3 + m + j]] = True
    x, cost = batched_lm(residuals, x0, lower, upper, iterations=iterations, colors=colors, sparsity=sparsity)
    best = np.argmin(cost.reshape(g_count, ns), axis=1) + np.arange(g_count) * ns
    return x[best, :3]


def fit_groups(observed: np.ndarray, roots: np.ndarray, normals: np.ndarray, elevation: np.ndarray,
               groups: np.ndarray, *, members_per_group: int = 6, iterations: int = 12,
               n_jobs: int = 1, chunk: int = 48) -> StrandParameters:
    """Fit the strand model per group (section 3.6.5), then each hair's own azimuth and length.

    Parameters
    ----------
    observed : (T, K, 2) float
        Traced hairs root first, resampled at ``K`` points equally spaced in arc length.
    roots, normals : (T, 3) float
        Root position and skin normal from the mesh.
    elevation : (T,) float
        Growth elevation above the skin per hair (0 for eyebrows: tangent growth).
    groups : (T,) int
        Group of each hair (globally numbered).
    members_per_group : int
        Hairs of a group used for its shared ``(r, theta, g)`` (spread over the group's lengths).
    iterations : int
        Levenberg-Marquardt steps.
    n_jobs : int
        joblib workers (threads) over chunks of groups; the result does not depend on it.
    chunk : int
        Groups per joblib task.

    Returns
    -------
    StrandParameters
    """
    observed = np.asarray(observed, float)
    t, k, _ = observed.shape
    params_shape = (t,)
    if t == 0:
        z = np.zeros(0)
        return StrandParameters(np.zeros((0, 3)), np.zeros((0, 3)), z, z, z, z, z, z, z)
    segments = SEGMENTS
    elev = np.broadcast_to(np.asarray(elevation, float), params_shape).copy()
    chord = observed[:, -1] - observed[:, 0]
    arc = np.sum(np.linalg.norm(np.diff(observed, axis=1), axis=2), axis=1)
    az0, fore = initial_azimuth(normals, elev, chord)
    # A hair seen nearly end-on could be arbitrarily long; the trace bounds it to 2.5x its length.
    l0 = np.minimum(np.clip(np.linalg.norm(chord, axis=1) / fore, 1e-3, None), 2.5 * arc + 1e-3)
    ids = np.unique(groups)
    members = [_pick_members(np.nonzero(groups == g)[0], arc, members_per_group) for g in ids]
    # Chunks of similar-sized groups: each chunk pads its groups to its own largest one.
    order = np.argsort([mem.size for mem in members], kind="stable")
    tasks = [order[i: i + chunk] for i in range(0, order.size, chunk)]
    run = Parallel(n_jobs=n_jobs, prefer="threads")
    # One BLAS thread for every worker, set once outside them (a limit set and restored inside
    # each thread would race, and BLAS thread counts change the last bits of the sums).
    with threadpool_limits(limits=1, user_api="blas"):
        fitted = run(delayed(_group_chunk)(observed, roots, normals, elev, az0, l0, arc,
                                           [members[j] for j in task], max(members[j].size for j in task),
                                           segments, iterations) for task in tasks)
    shared = np.zeros((ids.size, 3))
    for task, values in zip(tasks, fitted):
        shared[task] = values
    per_group = np.zeros((int(ids.max()) + 1, 3))
    per_group[ids] = shared
    r, th, gr = per_group[groups].T

    def residuals(x):
        proj = project_strands(roots, normals, x[:, 0], elev, x[:, 1], r, th, gr, segments)
        return strand_energy_residuals(resample_arclength(proj, k), observed)

    lower = np.stack([np.full(t, -4 * np.pi), np.full(t, 1e-3)], axis=1)
    upper = np.stack([np.full(t, 4 * np.pi), 2.5 * arc + 1e-3], axis=1)
    x, cost = batched_lm(residuals, np.stack([az0, l0], axis=1), lower, upper, iterations=iterations)
    log.debug("fitted %d hairs in %d groups, median energy %.3g px^2", t, ids.size, float(np.median(cost)))
    return StrandParameters(roots=np.asarray(roots, float), normals=np.asarray(normals, float), azimuth=x[:, 0],
                            elevation=elev, length=x[:, 1], radius=r, theta=th, gravity=gr, cost=cost)
