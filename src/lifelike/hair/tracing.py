"""Individual hair traces, section 3.4.2, Eq. (3.5), and endpoint labels, section 3.4.3, Eq. (3.6).

``H`` is thinned to one-pixel curves; a curve is cut at junctions and wherever two consecutive
pixels' orientations differ by more than 10 degrees (Eq. 3.5); the pieces are walked into ordered
pixel lists; pieces whose free endpoints lie within 3 px with orientations within 10 degrees are
re-joined, pairwise, so a chain can grow through several joins (hairs broken by a crossing or a
shadow). Finally each hair's root is the endpoint nearer its region's landmark (Eq. 3.6).
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.ndimage import binary_closing
from scipy.spatial import cKDTree
from skimage.morphology import skeletonize

from .orientation import orientation_difference

__all__ = ["trace_hairs", "rejoin_traces", "orient_from_landmark", "trace_direction"]

log = logging.getLogger(__name__)

_FORWARD = ((0, 1), (1, -1), (1, 0), (1, 1))


def _skeleton_graph(skeleton: np.ndarray, orientation: np.ndarray, max_turn: float):
    rows, cols = np.nonzero(skeleton)
    n = rows.size
    index = np.full(skeleton.shape, -1, np.int64)
    index[rows, cols] = np.arange(n)
    h, w = skeleton.shape
    pad = np.zeros((h + 2, w + 2), bool)
    pad[1:-1, 1:-1] = skeleton
    edges = []
    for dr, dc in _FORWARD:
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        ok[ok] &= skeleton[r2[ok], c2[ok]]
        if dr != 0 and dc != 0:
            # Drop a diagonal step that a 4-connected corner pixel already links (staircases
            # would otherwise look like junctions).
            corner = pad[rows + 1, cols + 1 + dc] | pad[rows + 1 + dr, cols + 1]
            ok &= ~corner
        a = np.nonzero(ok)[0]
        edges.append(np.stack([a, index[r2[a], c2[a]]], axis=1))
    edges = np.concatenate(edges) if edges else np.zeros((0, 2), np.int64)
    degree = np.bincount(edges.ravel(), minlength=n)
    o = orientation[rows, cols]
    keep = (degree[edges[:, 0]] <= 2) & (degree[edges[:, 1]] <= 2)  # junction pixels leave
    keep &= orientation_difference(o[edges[:, 0]], o[edges[:, 1]]) <= max_turn  # Eq. (3.5)
    edges = edges[keep]
    alive = degree <= 2
    return rows, cols, edges, alive


def _walk_paths(n: int, edges: np.ndarray, alive: np.ndarray) -> list[np.ndarray]:
    nbr = np.full((n, 2), -1, np.int64)
    count = np.zeros(n, np.int64)
    for a, b in edges:  # every node keeps <= 2 neighbours after the junction cut
        nbr[a, count[a]] = b
        count[a] += 1
        nbr[b, count[b]] = a
        count[b] += 1
    seen = ~alive.copy()
    paths = []
    starts = list(np.nonzero(alive & (count <= 1))[0]) + list(np.nonzero(alive & (count == 2))[0])
    for s in starts:
        if seen[s]:
            continue
        path = [s]
        seen[s] = True
        prev, cur = -1, s
        while True:
            a, b = nbr[cur]
            nxt = a if a != prev and a >= 0 and not seen[a] else (b if b >= 0 and not seen[b] else -1)
            if nxt < 0:
                break
            path.append(nxt)
            seen[nxt] = True
            prev, cur = cur, nxt
        paths.append(np.asarray(path, np.int64))
    return paths


def trace_direction(path: np.ndarray, at_end: bool, span: int = 5) -> np.ndarray:
    """Unit direction of a trace leaving its start (``at_end=False``) or end, over ``span`` px."""
    p = path[::-1] if at_end else path
    q = p[min(span, len(p) - 1)] - p[0]
    return -q / max(np.linalg.norm(q), 1e-12)


def rejoin_traces(paths: list[np.ndarray], *, max_gap: float = 3.0, max_turn: float = np.deg2rad(10.0),
                  span: int = 5) -> list[np.ndarray]:
    """Re-join traces whose free endpoints are close and aligned (section 3.4.2).

    Two endpoints join when they are within ``max_gap`` pixels and the two traces' directions
    there, and the gap between them when it is longer than 1.5 px, agree within ``max_turn``.
    Joins are taken closest first, each endpoint at most once, so chains of several pieces form
    pairwise.

    Parameters
    ----------
    paths : list of (n_i, 2) float
        Ordered pixel coordinates.

    Returns
    -------
    list of (m_j, 2) float
    """
    if len(paths) < 2:
        return list(paths)
    ends = np.array([[p[0], p[-1]] for p in paths], float).reshape(-1, 2)  # 2t + 0 start, 2t + 1 end
    # Direction pointing *out* of the trace at each endpoint.
    out = np.array([d for p in paths for d in (trace_direction(p, False, span), trace_direction(p, True, span))])
    pairs = cKDTree(ends).query_pairs(max_gap, output_type="ndarray")
    pairs = pairs[(pairs[:, 0] // 2) != (pairs[:, 1] // 2)]
    if pairs.size == 0:
        return list(paths)
    a, b = pairs[:, 0], pairs[:, 1]
    gap = ends[b] - ends[a]
    dist = np.linalg.norm(gap, axis=1)
    # Continuing straight: the out-directions are opposite.
    ok = np.sum(out[a] * -out[b], axis=1) >= np.cos(max_turn)
    gdir = gap / np.maximum(dist[:, None], 1e-12)
    long_gap = dist > 1.5
    ok &= ~long_gap | (np.sum(out[a] * gdir, axis=1) >= np.cos(2 * max_turn))
    order = np.argsort(dist[ok], kind="stable")
    a, b = a[ok][order], b[ok][order]
    partner = np.full(ends.shape[0], -1, np.int64)
    for i, j in zip(a, b):
        if partner[i] < 0 and partner[j] < 0:
            partner[i], partner[j] = j, i
    # Walk chains from trace endpoints that have no partner on one side.
    used = np.zeros(len(paths), bool)
    joined = []

    def chain(start_end: int) -> np.ndarray:
        pieces, e = [], start_end
        while True:
            t = e // 2
            used[t] = True
            piece = paths[t] if e % 2 == 0 else paths[t][::-1]
            pieces.append(piece)
            other = e ^ 1
            nxt = partner[other]
            if nxt < 0 or used[nxt // 2]:
                break
            e = nxt
        return np.concatenate(pieces, axis=0)

    for t in range(len(paths)):
        if used[t]:
            continue
        if partner[2 * t] < 0:
            joined.append(chain(2 * t))
        elif partner[2 * t + 1] < 0:
            joined.append(chain(2 * t + 1))
    for t in range(len(paths)):  # closed loops of joins
        if not used[t]:
            joined.append(chain(2 * t))
    return joined


def trace_hairs(hair: np.ndarray, orientation: np.ndarray, *, max_turn_deg: float = 10.0,
                max_gap: float = 3.0, min_pixels: int = 4) -> list[np.ndarray]:
    """Trace ``H`` into ordered pixel lists (section 3.4.2).

    Parameters
    ----------
    hair : (h, w) bool
        ``H``.
    orientation : (h, w) float
        ``O`` (radians, period pi).
    max_turn_deg : float
        Eq. (3.5)'s threshold, also used for re-joining.
    max_gap : float
        Re-joining distance (the thesis's 3 px: a hair's width).
    min_pixels : int
        Shorter traces are dropped (noise).

    Returns
    -------
    list of (n_i, 2) float64
        ``(x, y)`` = ``(col, row)`` of each hair's pixels, in order (not yet root-first).
    """
    # Close one-pixel gaps first: the ridge test of H leaves aliased diagonal hairs dotted.
    closed = binary_closing(np.asarray(hair, bool), np.ones((3, 3), bool)) | hair
    skeleton = skeletonize(closed)
    max_turn = np.deg2rad(max_turn_deg)
    rows, cols, edges, alive = _skeleton_graph(skeleton, orientation, max_turn)
    paths = _walk_paths(rows.size, edges, alive)
    xy = np.stack([cols, rows], axis=1).astype(float)
    pieces = [xy[p] for p in paths if p.size >= 2]
    joined = rejoin_traces(pieces, max_gap=max_gap, max_turn=max_turn)
    out = [p for p in joined if p.shape[0] >= min_pixels]
    log.debug("traced %d hairs from %d skeleton pixels (%d pieces)", len(out), rows.size, len(pieces))
    return out


def orient_from_landmark(paths: list[np.ndarray], anchors: np.ndarray) -> list[np.ndarray]:
    """Put each trace root first: the endpoint nearer its anchor landmark, Eq. (3.6).

    Parameters
    ----------
    paths : list of (n_i, 2) float
    anchors : (T, 2) float
        The landmark of each trace's region (nose tip, nose top or eye centre).

    Returns
    -------
    list of (n_i, 2) float
    """
    out = []
    for p, a in zip(paths, np.asarray(anchors, float)):
        out.append(p if np.linalg.norm(p[0] - a) <= np.linalg.norm(p[-1] - a) else p[::-1])
    return out
