"""Re-mesh a face surface as a pixel grid with a known correspondence (for ground-truth tests).

The surface is rasterised frontally (optionally turned in the image plane so the grid lines follow
nothing of the original topology) and :func:`lifelike.face.coarse.grid_mesh` triangulates the covered
pixels, like the pixel-aligned meshes of real photos. Each new vertex is placed exactly on the
original surface, and its source triangle and barycentrics are returned, so any per-vertex field of
the original (an expression delta) has an exact value on the new mesh.
"""

from __future__ import annotations

import numpy as np

from lifelike.face.coarse import grid_mesh
from lifelike.render.raster import rasterize
from lifelike.types import Mesh, PixelSurface

__all__ = ["resample_surface"]


def _rotation_z(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def resample_surface(vertices_yup: np.ndarray, triangles: np.ndarray, n_vertices: int, *,
                     turn_degrees: float = 17.0, max_depth_step: float = 6.0,
                     remove_centre: np.ndarray | None = None, remove_radius: float = 0.0):
    """A grid re-meshing of a Y-up, +Z-facing surface with about ``n_vertices`` vertices.

    Parameters
    ----------
    vertices_yup : (n, 3) float
    triangles : (m, 3) int
    n_vertices : int
        Wanted vertex count (the grid spacing is chosen from the projected area).
    turn_degrees : float
        In-plane rotation of the grid relative to the face.
    max_depth_step : float
        Grid triangles whose depth range exceeds this many grid steps are dropped (no bridging
        across occlusions).
    remove_centre : (3,) float, optional
        With ``remove_radius`` (input units): the surface within this frontal disc is removed and
        the hole closed with a smooth biharmonic fill (the cyclops case of section 4.7).

    Returns
    -------
    mesh : Mesh
        New vertices on the surface (same frame and units as the input), grid triangles.
    source_triangle : (k,) int64
        Original triangle under each new vertex (-1 on the fill).
    barycentric : (k, 3) float64
        Barycentrics there (0 on the fill).
    """
    from skimage.restoration import inpaint_biharmonic

    v = np.asarray(vertices_yup, np.float64)
    t = np.asarray(triangles, np.int64)
    rot = _rotation_z(turn_degrees)
    flip = np.array([1.0, -1.0, -1.0])
    p = v @ rot.T * flip  # image-like: y down, z away
    lo, hi = p[:, :2].min(0), p[:, :2].max(0)
    e = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    area = 0.5 * np.abs(e[:, 2][e[:, 2] < 0]).sum()  # front-facing projected area
    scale = np.sqrt(n_vertices / max(area, 1e-300))
    width, height = (np.ceil((hi - lo) * scale) + 3).astype(int)
    offset = np.array([1 - lo[0] * scale, 1 - lo[1] * scale, 0.0])
    screen = p * scale + offset
    frags = rasterize(screen, t, int(width), int(height))
    depth = np.where(frags.mask, frags.depth, np.nan)
    tri_img, bary_img = frags.triangle.copy(), frags.barycentric.copy()
    if remove_centre is not None and remove_radius > 0:
        c = (np.asarray(remove_centre, np.float64) @ rot.T * flip) * scale + offset
        rr, cc = np.mgrid[0:height, 0:width]
        hole = (cc - c[0]) ** 2 + (rr - c[1]) ** 2 <= (remove_radius * scale) ** 2
        ring = (cc - c[0]) ** 2 + (rr - c[1]) ** 2 <= (1.6 * remove_radius * scale) ** 2
        unknown = (hole | ~frags.mask) & ring
        r0, r1 = np.nonzero(ring.any(axis=1))[0][[0, -1]]
        c0, c1 = np.nonzero(ring.any(axis=0))[0][[0, -1]]
        box = np.s_[r0:r1 + 1, c0:c1 + 1]
        filled = inpaint_biharmonic(np.nan_to_num(depth)[box], unknown[box])
        depth[box] = np.where(unknown[box], filled, depth[box])
        tri_img[unknown], bary_img[unknown] = -1, 0.0
    mask = np.isfinite(depth)
    grid = grid_mesh(PixelSurface(depth=depth, normals=np.zeros(depth.shape + (3,)), mask=mask))
    col, row = grid.pixel[:, 0], grid.pixel[:, 1]
    src_tri, bary = tri_img[row, col], bary_img[row, col]
    verts = ((grid.vertices - offset) / scale * flip) @ rot  # back to the input frame
    exact = src_tri >= 0
    verts[exact] = np.einsum("kj,kjc->kc", bary[exact], v[t[src_tri[exact]]])
    z = grid.vertices[:, 2][grid.triangles]
    keep = (z.max(axis=1) - z.min(axis=1)) <= max_depth_step
    return Mesh(vertices=verts, triangles=grid.triangles[keep], pixel=grid.pixel), src_tri, bary
