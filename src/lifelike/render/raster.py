"""A vectorised z-buffer triangle rasteriser (numpy only): depth, triangle id and barycentrics.

How it works
------------
Vertices are snapped to 1/256 pixel and coverage is decided by exact integer edge functions with
the top-left tie rule, so two triangles that share an edge never both cover, nor both miss, a
pixel centre on it. Each triangle's pixel-centre box is cut into tiles of at most 32 pixels a
side; tiles are grouped by padded box size and every group is tested with broadcasting (the edge
function is separable in x and y), in chunks of ``chunk_pixels`` candidates, with no Python loop
per triangle or pixel. The z-test is ``np.minimum.at`` into a depth buffer; each candidate equal
to the buffer after the update writes its triangle id. Barycentrics are computed once at the
end for the winning triangle of each pixel, in float64 from the unsnapped vertices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from lifelike.vectors import unit_rows

__all__ = ["Fragments", "rasterize", "render", "interpolate", "face_normals", "vertex_normals", "render_normals"]

logger = logging.getLogger(__name__)

_SUB_BITS = 8  # sub-pixel precision of the coverage test: 1/256 pixel
_GUARD = float(2**20)  # |x|, |y| beyond this (pixels) would overflow int64 edge functions


@dataclass(frozen=True)
class Fragments:
    """What :func:`rasterize` sees at each pixel centre.

    Attributes
    ----------
    depth : (h, w) float64
        Screen depth of the nearest surface, ``+inf`` where empty.
    triangle : (h, w) int64
        Index of the visible triangle, ``-1`` where empty.
    barycentric : (h, w, 3) float64
        Screen-space barycentrics of the pixel centre in the visible triangle (0 where empty).
    triangles : (m, 3) int64 or None
        The triangles that were rasterised (so :func:`interpolate` can find the vertices).
    vertex_depth : (n,) float64 or None
        Per-vertex camera depth when rasterised with ``perspective=True``; :func:`interpolate`
        then uses perspective-correct weights.
    """

    depth: np.ndarray
    triangle: np.ndarray
    barycentric: np.ndarray
    triangles: np.ndarray | None = None
    vertex_depth: np.ndarray | None = None

    @property
    def mask(self) -> np.ndarray:
        """(h, w) bool: pixels covered by some triangle."""
        return self.triangle >= 0

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.triangle.shape[0]), int(self.triangle.shape[1]))


def _check_mesh(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must be (n, 3), got shape {vertices.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"triangles must be (m, 3), got shape {triangles.shape}")
    if not np.issubdtype(triangles.dtype, np.integer):
        raise ValueError(f"triangles must be integers, got {triangles.dtype}")
    triangles = triangles.astype(np.int64, copy=False)
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise ValueError(
            f"triangle indices must lie in [0, {len(vertices)}), got [{triangles.min()}, {triangles.max()}]"
        )
    return vertices, triangles


def _edge_setup(fx: np.ndarray, fy: np.ndarray):
    """Integer edge-function coefficients of triangles with fixed-point corners ``fx, fy (3, m)``.

    Corners must be ordered so that the doubled signed area is positive. Returns ``A, B, C``
    ``(3, m)`` int64 with ``E_i(p) = A_i p_x + B_i p_y + C_i`` (edge ``i`` is opposite corner
    ``i``), the top-left bias already folded into ``C`` so that "inside" is ``E_i >= 0`` for all i.
    """
    a, b = [1, 2, 0], [2, 0, 1]
    xa, ya, xb, yb = fx[a], fy[a], fx[b], fy[b]
    dx, dy = xb - xa, yb - ya
    C = dy * xa - dx * ya
    # Tie rule: an edge owns the pixel centres on it iff it runs "up" (dy < 0) or is horizontal
    # and runs right. The rule is antisymmetric under reversal, so a shared edge has one owner.
    owned = (dy < 0) | ((dy == 0) & (dx > 0))
    C -= ~owned
    return -dy, dx, C


def rasterize(
    screen_vertices: np.ndarray,
    triangles: np.ndarray,
    width: int,
    height: int,
    *,
    cull_backfaces: bool = False,
    perspective: bool = False,
    chunk_pixels: int = 1 << 17,
) -> Fragments:
    """Rasterise triangles with a z-buffer (nearest, i.e. smallest depth, wins).

    Parameters
    ----------
    screen_vertices : (n, 3) float
        ``(x_px, y_px, depth)`` per vertex, e.g. from a camera's ``project``. Pixel centres are
        at integers: pixel ``(0, 0)`` covers ``[-0.5, 0.5]^2``.
    triangles : (m, 3) int
        Vertex indices. A pixel belongs to a triangle if its centre is inside (top-left rule on
        edges: no cracks and no double coverage along shared edges).
    width, height : int
        Image size in pixels.
    cull_backfaces : bool
        Drop triangles whose signed screen area is positive (back-facing under the
        :class:`lifelike.types.Mesh` winding: front faces have negative signed area, y down).
    perspective : bool
        The depth column is pinhole camera depth ``Z`` (as from :class:`PinholeCamera`): depth is
        interpolated as ``1 / sum(b_i / Z_i)`` (exact for planar triangles) and :func:`interpolate`
        applies perspective-correct weights ``b_i / Z_i / sum_j(b_j / Z_j)``. With ``False`` depth
        is interpolated linearly in screen space (exact for the orthographic camera).
    chunk_pixels : int
        Candidate pixels processed at once; bounds the temporary memory (about 40 bytes each).

    Returns
    -------
    Fragments
        ``barycentric`` is always with respect to screen positions, exact (not clamped): a centre
        within 1/256 pixel of an edge, covered because of the snapping, may get a weight slightly
        below 0 (by at most about ``0.004 / triangle size in pixels``).

    Notes
    -----
    Triangles with a non-finite vertex, a vertex beyond ``2**20`` pixels from the origin, or
    (with ``perspective``) a vertex at ``Z <= 0`` are skipped: there is no near-plane clipping.
    """
    vertices, triangles = _check_mesh(screen_vertices, triangles)
    width, height = int(width), int(height)
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    edges = _screen_edges(vertices, triangles, width, height, cull_backfaces=cull_backfaces, perspective=perspective)
    depth_buf, tri_buf, n_candidates = _z_buffer(edges, width, height, perspective, chunk_pixels)
    bary = _barycentrics(vertices, triangles, tri_buf, width, max(chunk_pixels, 1 << 20))
    logger.debug(
        "rasterize: %d of %d triangles, %d candidates, %d pixels covered",
        len(edges.ids), len(triangles), n_candidates, int((tri_buf >= 0).sum()),
    )
    return Fragments(
        depth=depth_buf.reshape(height, width),
        triangle=tri_buf.reshape(height, width),
        barycentric=bary.reshape(height, width, 3),
        triangles=triangles,
        vertex_depth=vertices[:, 2].copy() if perspective else None,
    )


@dataclass(frozen=True)
class _ScreenEdges:
    """The triangles that may cover a pixel centre, set up for the coverage test (``(3, m)`` rows
    per corner or edge, ``(m,)`` per triangle).

    ``ids`` are their indices in the input; ``A, B, C`` their integer edge functions
    (:func:`_edge_setup`); ``x0..y1`` their pixel-centre boxes, clipped to the image; ``plane`` the
    depth (or, in perspective, ``1 / Z``) plane of each (:func:`_depth_plane`).
    """

    ids: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    plane: np.ndarray


def _screen_edges(vertices: np.ndarray, triangles: np.ndarray, width: int, height: int, *,
                  cull_backfaces: bool, perspective: bool) -> _ScreenEdges:
    """Snap the corners to fixed point and keep the usable, image-touching, non-degenerate triangles."""
    # Corner coordinates as (3, m) rows: row k holds corner k of every triangle.
    corner = triangles.T
    X, Y, Z = (column[corner] for column in np.ascontiguousarray(vertices.T))
    with np.errstate(invalid="ignore"):
        usable = (np.isfinite(X) & np.isfinite(Y) & np.isfinite(Z)).all(axis=0)
        usable &= (np.abs(X) < _GUARD).all(axis=0) & (np.abs(Y) < _GUARD).all(axis=0)
        if perspective:
            usable &= (Z > 0).all(axis=0)
    if not usable.all():
        logger.debug("rasterize: %d triangles with unusable vertices skipped", int((~usable).sum()))
        X, Y = np.where(usable, X, 0.0), np.where(usable, Y, 0.0)
    scale = float(1 << _SUB_BITS)
    fx = np.rint(X * scale).astype(np.int64)
    fy = np.rint(Y * scale).astype(np.int64)
    # Pixel-centre bounding boxes (ceil of min, floor of max), clipped to the image: in a dense
    # mesh most triangles hold no pixel centre and leave here.
    x0 = np.maximum(-((-np.minimum(np.minimum(fx[0], fx[1]), fx[2])) >> _SUB_BITS), 0)
    x1 = np.minimum(np.maximum(np.maximum(fx[0], fx[1]), fx[2]) >> _SUB_BITS, width - 1)
    y0 = np.maximum(-((-np.minimum(np.minimum(fy[0], fy[1]), fy[2])) >> _SUB_BITS), 0)
    y1 = np.minimum(np.maximum(np.maximum(fy[0], fy[1]), fy[2]) >> _SUB_BITS, height - 1)
    usable &= (x1 >= x0) & (y1 >= y0)
    ids = np.flatnonzero(usable)
    fx, fy, x0, x1, y0, y1 = fx[:, ids], fy[:, ids], x0[ids], x1[ids], y0[ids], y1[ids]
    area2 = (fx[1] - fx[0]) * (fy[2] - fy[0]) - (fy[1] - fy[0]) * (fx[2] - fx[0])
    keep = (area2 < 0) if cull_backfaces else (area2 != 0)
    if not keep.all():
        ids, area2 = ids[keep], area2[keep]
        fx, fy, x0, x1, y0, y1 = fx[:, keep], fy[:, keep], x0[keep], x1[keep], y0[keep], y1[keep]
    # Reorder corners of clockwise-in-fixed-point triangles so every area is positive.
    flip = area2 < 0
    for f in (fx, fy):
        f[1], f[2] = np.where(flip, f[2], f[1]), np.where(flip, f[1], f[2])
    A, B, C = _edge_setup(fx, fy)
    zs = Z[:, ids]
    plane = _depth_plane(X[:, ids], Y[:, ids], 1.0 / zs if perspective else zs)
    return _ScreenEdges(ids=ids, A=A, B=B, C=C, x0=x0, x1=x1, y0=y0, y1=y1, plane=plane)


def _z_buffer(edges: _ScreenEdges, width: int, height: int, perspective: bool, chunk_pixels: int):
    """The depth test over every covered candidate: depth and triangle buffers ``(h * w,)`` and the
    number of candidates tested."""
    depth_buf = np.full(width * height, np.inf)
    tri_buf = np.full(width * height, -1, dtype=np.int64)
    A, B, C, plane, ids = edges.A, edges.B, edges.C, edges.plane, edges.ids
    items = _work_items(A, B, C, edges.x0, edges.x1, edges.y0, edges.y1)
    n_candidates = 0
    for item_t, ox, oy, iw, ih, pw, ph in _groups(items, chunk_pixels):
        n_candidates += item_t.size * pw * ph
        t, px, py = _covered(A, B, C, item_t, ox, oy, iw, ih, pw, ph)
        d = plane[0, t] * px + plane[1, t] * py + plane[2, t]
        if perspective:
            d = 1.0 / d
        pid = py * width + px
        np.minimum.at(depth_buf, pid, d)
        win = d <= depth_buf[pid]
        tri_buf[pid[win]] = ids[t[win]]
    return depth_buf, tri_buf, n_candidates


_TILE = 32  # large triangles are cut into tiles of at most this many pixels a side
_SIZES = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16, 20, 24, 28, 32])  # padded box sides
_SIZE_CLASS = np.searchsorted(_SIZES, np.arange(_TILE + 1)).astype(np.int16)  # box side -> class
_COARSE_CLASS = np.searchsorted(_SIZES, 2 ** np.ceil(np.log2(_SIZES))).astype(np.int16)  # class -> power of 2
_MIN_GROUP = 512  # items below which a group is merged into the power-of-two classes


def _depth_plane(xs, ys, zs) -> np.ndarray:
    """``(3, m)`` coefficients ``(a, b, c)`` of ``z = a x + b y + c`` over each triangle.

    ``xs, ys, zs`` are ``(3, m)``: one row per corner.
    """
    dx1, dy1 = xs[1] - xs[0], ys[1] - ys[0]
    dx2, dy2 = xs[2] - xs[0], ys[2] - ys[0]
    dz1, dz2 = zs[1] - zs[0], zs[2] - zs[0]
    det = dx1 * dy2 - dy1 * dx2
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate triangles are never drawn
        za = (dz1 * dy2 - dz2 * dy1) / det
        zb = (dz2 * dx1 - dz1 * dx2) / det
        return np.stack([za, zb, zs[0] - za * xs[0] - zb * ys[0]])


def _work_items(A, B, C, x0, x1, y0, y1):
    """Cut each triangle's pixel box into tiles of at most ``_TILE`` pixels a side.

    Returns ``(tri, ox, oy, w, h)`` per tile, dropping tiles that some edge excludes entirely
    (the corners of a large triangle's box).
    """
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    if bw.size == 0 or (bw.max() <= _TILE and bh.max() <= _TILE):
        return np.arange(bw.size), x0, y0, bw, bh
    ntx, nty = -(-bw // _TILE), -(-bh // _TILE)
    n = ntx * nty
    tri = np.repeat(np.arange(len(bw)), n)
    k = np.arange(tri.size) - np.repeat(np.cumsum(n) - n, n)
    ty, tx = np.divmod(k, ntx[tri])
    ox, oy = x0[tri] + tx * _TILE, y0[tri] + ty * _TILE
    w = np.minimum(_TILE, x1[tri] - ox + 1)
    h = np.minimum(_TILE, y1[tri] - oy + 1)
    if tri.size > len(bw):  # some triangles were tiled: drop tiles fully outside an edge
        keep = np.ones(tri.size, dtype=bool)
        qx0, qy0 = ox << _SUB_BITS, oy << _SUB_BITS
        qx1, qy1 = (ox + w - 1) << _SUB_BITS, (oy + h - 1) << _SUB_BITS
        for i in range(3):
            a, b, c = A[i, tri], B[i, tri], C[i, tri]
            best = np.maximum(a * qx0, a * qx1) + np.maximum(b * qy0, b * qy1) + c
            keep &= best >= 0
        tri, ox, oy, w, h = tri[keep], ox[keep], oy[keep], w[keep], h[keep]
    return tri, ox, oy, w, h


def _groups(items, chunk_pixels):
    """Yield batches of work items that share one padded box size ``(pw, ph)``."""
    tri, ox, oy, w, h = items
    if tri.size == 0:
        return
    cw = _SIZE_CLASS[w]
    ch = _SIZE_CLASS[h]
    key = cw * len(_SIZES) + ch
    # Each group costs a few dozen numpy calls: sparse groups take the power-of-two classes.
    sparse = np.bincount(key, minlength=len(_SIZES) ** 2)[key] < _MIN_GROUP
    cw = np.where(sparse, _COARSE_CLASS[cw], cw)
    ch = np.where(sparse, _COARSE_CLASS[ch], ch)
    key = (cw * len(_SIZES) + ch).astype(np.int16)  # small ints: numpy's stable sort is a radix sort
    order = np.argsort(key, kind="stable")
    key = key[order]
    bounds = np.flatnonzero(np.diff(key)) + 1
    for lo, hi in zip(np.r_[0, bounds], np.r_[bounds, key.size]):
        sel = order[lo:hi]
        pw, ph = int(_SIZES[cw[sel[0]]]), int(_SIZES[ch[sel[0]]])
        rows = max(1, chunk_pixels // (pw * ph))
        for a in range(0, sel.size, rows):
            s = sel[a : a + rows]
            yield tri[s], ox[s], oy[s], w[s], h[s], pw, ph


def _covered(A, B, C, t, ox, oy, w, h, pw, ph):
    """Pixel centres inside their triangle for a batch of boxes padded to ``pw x ph``.

    The edge functions are separable, ``E = (A x + C) + (B y)``, so each edge is one broadcast
    comparison of a ``(r, 1, pw)`` against a ``(r, ph, 1)`` array. Padding columns and rows get a
    sentinel that fails the comparison.
    """
    cols = np.arange(pw, dtype=np.int64)
    rows = np.arange(ph, dtype=np.int64)
    qx = (ox[:, None] + cols) << _SUB_BITS  # (r, pw)
    qy = (oy[:, None] + rows) << _SUB_BITS  # (r, ph)
    big = np.int64(1) << 62
    col_pad = cols >= w[:, None]
    row_pad = rows >= h[:, None]
    inside = None
    for i in range(3):
        neg_x = -(A[i, t][:, None] * qx + C[i, t][:, None])
        neg_x[col_pad] = big
        e_y = B[i, t][:, None] * qy
        e_y[row_pad] = -big
        test = e_y[:, :, None] >= neg_x[:, None, :]
        inside = test if inside is None else np.logical_and(inside, test, out=inside)
    r, j, k = np.nonzero(inside)
    return t[r], ox[r] + k, oy[r] + j


def _barycentrics(vertices, triangles, tri_buf, width, chunk) -> np.ndarray:
    """Float64 screen barycentrics ``(h*w, 3)`` of every covered pixel centre in its triangle."""
    bary = np.zeros((tri_buf.shape[0], 3))
    rows, cols = np.nonzero(tri_buf.reshape(-1, width) >= 0)
    if rows.size == 0:
        return bary
    pids = rows * width + cols
    used = np.zeros(len(triangles), bool)
    used[tri_buf[pids]] = True
    used = np.flatnonzero(used)
    local = np.zeros(len(triangles), np.int64)
    local[used] = np.arange(used.size)
    corner = triangles[used].T
    xs, ys = vertices[:, 0][corner], vertices[:, 1][corner]
    # b1 and b2 as planes a x + b y + c over pixel coordinates, one row of 6 per triangle (both
    # vanish at corner 0); b0 = 1 - b1 - b2.
    dx1, dy1, dx2, dy2 = xs[1] - xs[0], ys[1] - ys[0], xs[2] - xs[0], ys[2] - ys[0]
    inv = 1.0 / (dx1 * dy2 - dy1 * dx2)
    planes = np.empty((used.size, 6))
    planes[:, 0], planes[:, 1] = dy2 * inv, -dx2 * inv
    planes[:, 3], planes[:, 4] = -dy1 * inv, dx1 * inv
    planes[:, 2] = -(planes[:, 0] * xs[0] + planes[:, 1] * ys[0])
    planes[:, 5] = -(planes[:, 3] * xs[0] + planes[:, 4] * ys[0])
    for a in range(0, pids.size, chunk):
        pid = pids[a : a + chunk]
        q = planes[local[tri_buf[pid]]]  # (k, 6)
        px, py = cols[a : a + chunk], rows[a : a + chunk]
        b = np.empty((pid.size, 3))
        b[:, 1] = q[:, 0] * px + q[:, 1] * py + q[:, 2]
        b[:, 2] = q[:, 3] * px + q[:, 4] * py + q[:, 5]
        b[:, 0] = 1.0 - b[:, 1] - b[:, 2]
        bary[pid] = b
    return bary


def render(vertices: np.ndarray, triangles: np.ndarray, camera, *, cull_backfaces: bool = False) -> Fragments:
    """Project ``vertices (n, 3)`` with ``camera`` (orthographic or pinhole) and rasterise them.

    Perspective-correct interpolation is switched on for cameras whose ``perspective`` is true.
    """
    screen = camera.project(vertices)
    return rasterize(
        screen, triangles, camera.width, camera.height,
        cull_backfaces=cull_backfaces, perspective=bool(getattr(camera, "perspective", False)),
    )


def interpolate(fragments: Fragments, vertex_values: np.ndarray, *, chunk_pixels: int = 1 << 20) -> np.ndarray:
    """Interpolate per-vertex values over the covered pixels.

    Parameters
    ----------
    fragments : Fragments
        From :func:`rasterize` (its ``triangles`` must be set).
    vertex_values : (n, c) or (n,) float
        One value (vector) per vertex.

    Returns
    -------
    (h, w, c) or (h, w) float64
        ``sum_i b_i v_i`` with the fragment's barycentrics (perspective-corrected when the
        fragments were rasterised with ``perspective=True``); 0 where empty.
    """
    return _interpolate(fragments, vertex_values, chunk_pixels, normalise=False)


def _interpolate(fragments, vertex_values, chunk_pixels, normalise):
    if fragments.triangles is None:
        raise ValueError("fragments carry no triangles; rasterise them with rasterize()")
    values = np.asarray(vertex_values, dtype=np.float64)
    squeeze = values.ndim == 1
    values = values[:, None] if squeeze else values
    h, w = fragments.shape
    out = np.zeros((h * w, values.shape[1]))
    tri = fragments.triangle.reshape(-1)
    bary = fragments.barycentric.reshape(-1, 3)
    covered = np.flatnonzero(tri >= 0)
    for a in range(0, covered.size, chunk_pixels):
        pid = covered[a : a + chunk_pixels]
        corner = fragments.triangles[tri[pid]]  # (k, 3)
        b = bary[pid]
        if fragments.vertex_depth is not None:
            b = b / fragments.vertex_depth[corner]
            b /= b.sum(axis=1, keepdims=True)
        v = b[:, 0, None] * values[corner[:, 0]]
        v += b[:, 1, None] * values[corner[:, 1]]
        v += b[:, 2, None] * values[corner[:, 2]]
        out[pid] = unit_rows(v) if normalise else v
    out = out.reshape(h, w, -1)
    return out[..., 0] if squeeze else out


def face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit normals ``(m, 3)`` of ``cross(v1 - v0, v2 - v0)``; 0 for degenerate triangles.

    For a front-facing :class:`lifelike.types.Mesh` triangle this points toward the camera (-z).
    """
    vertices, triangles = _check_mesh(vertices, triangles)
    n = _cross(vertices, triangles)
    return unit_rows(n)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(n, 3)`` (0 for vertices in no triangle)."""
    vertices, triangles = _check_mesh(vertices, triangles)
    n = _cross(vertices, triangles)  # length = 2 * area: the area weighting
    acc = np.stack(
        [np.bincount(triangles.reshape(-1), np.repeat(n[:, k], 3), minlength=len(vertices)) for k in range(3)],
        axis=1,
    )
    return unit_rows(acc)


def render_normals(
    mesh_vertices_screen: np.ndarray,
    triangles: np.ndarray,
    width: int,
    height: int,
    *,
    normals: np.ndarray | None = None,
    cull_backfaces: bool = False,
) -> tuple[Fragments, np.ndarray]:
    """Rasterise a mesh and its normals.

    Parameters
    ----------
    mesh_vertices_screen : (n, 3) float
        Screen (for the orthographic camera: image-space) vertices.
    triangles : (m, 3) int
    width, height : int
    normals : (n, 3) float, optional
        Vertex normals to interpolate; default :func:`vertex_normals` of the screen vertices
        (right for image-space meshes; pass camera-frame normals for a pinhole render).

    Returns
    -------
    fragments : Fragments
    normal_image : (h, w, 3) float64
        Interpolated, renormalised unit normals; 0 where empty.
    """
    frags = rasterize(mesh_vertices_screen, triangles, width, height, cull_backfaces=cull_backfaces)
    if normals is None:
        normals = vertex_normals(mesh_vertices_screen, triangles)
    return frags, _interpolate(frags, normals, 1 << 20, normalise=True)


def _cross(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    v0, v1, v2 = (vertices[triangles[:, k]] for k in range(3))
    return np.cross(v1 - v0, v2 - v0)
