"""The head's texture atlas: MakeHuman's skin islands repacked to fill the square.

MakeHuman's body layout, cut to the head, leaves most of the square empty (the skin's islands
cover 22 % of it: the head island is twice as tall as wide and the rest are small). Every island
is scaled by the same factor (the layout's own relative texel densities and shapes are kept, so
every character still has the same UVs) and placed by a guillotine packer together with the
helpers' painted patches (eyes, teeth, tongue); the largest factor that fits is found by
bisection. The face then gets about twice the texels of the plain bounding-box scaling.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = ["pack_islands", "uv_islands", "HELPER_PATCHES"]

logger = logging.getLogger(__name__)

#: Atlas size (fraction of the square, width x height) of each helper's painted patch.
HELPER_PATCHES = {"eye": (0.12, 0.12), "teeth": (0.10, 0.04), "tongue": (0.10, 0.04)}


def uv_islands(uv: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n,) island label of each vertex (-1 for vertices no triangle uses): the connected
    components of ``triangles`` over vertices that are already split at UV seams."""
    n = len(uv)
    rows = np.concatenate([triangles[:, 0], triangles[:, 1], triangles[:, 2]])
    cols = np.concatenate([triangles[:, 1], triangles[:, 2], triangles[:, 0]])
    graph = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    used = np.zeros(n, bool)
    used[triangles.ravel()] = True
    return np.where(used, label, -1)


def _guillotine(sizes: np.ndarray, margin: float) -> np.ndarray | None:
    """(b, 2) lower-left corners placing boxes ``sizes (b, 2)`` (in that order) into the unit
    square with ``margin`` around each, or None if they do not fit."""
    free = [(0.0, 0.0, 1.0, 1.0)]  # x, y, w, h
    corners = np.zeros((len(sizes), 2))
    for b, (w, h) in enumerate(sizes + 2 * margin):
        fits = [i for i, r in enumerate(free) if r[2] >= w and r[3] >= h]
        if not fits:
            return None
        i = min(fits, key=lambda k: (free[k][2] * free[k][3], free[k][1], free[k][0]))
        x, y, fw, fh = free.pop(i)
        corners[b] = (x + margin, y + margin)
        # split along the shorter leftover: the larger free rectangle stays as large as possible
        if fw - w < fh - h:
            free += [(x + w, y, fw - w, h), (x, y + h, fw, fh - h)]
        else:
            free += [(x + w, y, fw - w, fh), (x, y + h, w, fh - h)]
        free = [r for r in free if r[2] > 1e-9 and r[3] > 1e-9]
    return corners


def pack_islands(uv: np.ndarray, triangles: np.ndarray, margin: float = 0.006,
                 patches: dict[str, tuple[float, float]] = HELPER_PATCHES) -> tuple[np.ndarray, dict]:
    """Repack the islands of a UV layout into the unit square (module docstring).

    Parameters
    ----------
    uv : (n, 2) float
        Vertex texture coordinates, vertices split at seams.
    triangles : (m, 3) int
    margin : float
        Empty border round every island and patch (fraction of the square): the bake's gutter.
    patches : dict of str -> (w, h)
        Extra rectangles to reserve (fixed size).

    Returns
    -------
    uv : (n, 2) float64
        The packed layout (unused vertices keep their coordinates).
    placed : dict of str -> (u0, u1, v0, v1)
        Where each patch went.
    """
    label = uv_islands(uv, triangles)
    islands = np.unique(label[label >= 0])
    lo = np.array([uv[label == i].min(axis=0) for i in islands])
    hi = np.array([uv[label == i].max(axis=0) for i in islands])
    extent = hi - lo
    fixed = np.array(list(patches.values()), np.float64).reshape(-1, 2)

    def attempt(scale):
        sizes = np.concatenate([extent * scale, fixed])
        order = np.argsort(-sizes.prod(axis=1), kind="stable")
        corners = _guillotine(sizes[order], margin)
        if corners is None:
            return None
        out = np.empty_like(corners)
        out[order] = corners
        return out

    low, high = 0.0, 1.0 / max(float(extent.max()), 1e-12)
    best = attempt(low)
    if best is None:
        raise ValueError("the helper patches alone do not fit the atlas")
    for _ in range(30):
        mid = 0.5 * (low + high)
        corners = attempt(mid)
        if corners is None:
            high = mid
        else:
            low, best = mid, corners
    out = np.asarray(uv, np.float64).copy()
    for k, i in enumerate(islands):
        members = label == i
        out[members] = (uv[members] - lo[k]) * low + best[k]
    placed = {}
    for k, (name, (w, h)) in enumerate(patches.items()):
        u0, v0 = best[len(islands) + k]
        placed[name] = (float(u0), float(u0 + w), float(v0), float(v0 + h))
    logger.info("packed %d UV islands at %.2fx their bounding-box scale", len(islands), low)
    return out, placed
