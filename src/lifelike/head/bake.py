"""Bake the person's detail and colour into the template's UV space (issue 10, part 2).

Every texel of the skin's UV layout is rasterised (:func:`lifelike.render.raster.rasterize` in UV
space gives its triangle and barycentrics), which gives its point ``P`` and unit normal ``N`` on
the wrapped head. The detailed surface of chapter 2 is a depth map ``D(x, y)`` in an
orthographic view, so the displacement ``t`` with ``P + t N`` on it solves
``P_z + t N_z = D(P_xy + t N_xy)`` (a fixed-point iteration, exact in 4-6 steps where the
surface faces the camera). The tangent-space normal map is the detailed normal (Eq. (2.8)'s
surface) at that point in the texel's (T, B, N) frame, built as the glTF writer builds it
(:func:`lifelike.io.gltf.vertex_tangents` in export space). Colour (the photo) and albedo (the
de-lit ``rho`` of Eq. (2.1)) are read where the camera sees the texel inside the face; unseen
texels take the colour of their mirror point (the template is left-right symmetric) when that is
seen, and otherwise a local average blending into the skin colour.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import binary_fill_holes, map_coordinates
from scipy.spatial import cKDTree

from lifelike.head.wrap import _sample
from lifelike.io.gltf import vertex_tangents
from lifelike.io.units import ExportTransform
from lifelike.render.raster import rasterize, vertex_normals
from lifelike.types import Mesh, PixelSurface

__all__ = ["HeadMaps", "bake_maps", "apply_displacement", "mirror_vertices", "seam_normals"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class HeadMaps:
    """The head's textures, ``(S, S)`` texels, row 0 at ``v = 1`` (image order).

    Attributes
    ----------
    displacement : (S, S) float64
        Offset along the wrapped head's normal to the detailed surface, image-space pixels
        (positive = outward); 0 where not seen.
    normal : (S, S, 3) float32
        Tangent-space normal map in [0, 1] (``(n + 1) / 2``; (0.5, 0.5, 1) where not seen).
    color : (S, S, 3) float32
        The photo, unseen texels filled.
    albedo : (S, S, 3) float32
        The de-lit albedo, filled alike.
    seen : (S, S) bool
        Texels the displacement (and normal) was measured at; colours are read from the photo at
        more texels (see ``colour_margin``).
    covered : (S, S) bool
        Texels inside the UV layout.
    """

    displacement: np.ndarray
    normal: np.ndarray
    color: np.ndarray
    albedo: np.ndarray
    seen: np.ndarray
    covered: np.ndarray


def mirror_vertices(vertices_yup: np.ndarray) -> np.ndarray:
    """(n,) index of each vertex's left-right mirror (nearest to ``(-X, Y, Z)``)."""
    flipped = vertices_yup * np.array([-1.0, 1.0, 1.0])
    return cKDTree(vertices_yup).query(flipped)[1]


def seam_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 3) area-weighted unit normals, equal on the copies of a vertex split along a UV seam."""
    _, weld = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
    weld = weld.ravel()
    welded = vertex_normals(np.zeros((weld.max() + 1, 3)) + _first(vertices, weld), weld[triangles])
    return welded[weld]


def _first(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    out = np.zeros((index.max() + 1,) + values.shape[1:])
    out[index] = values
    return out


def _texel_frags(mesh: Mesh, size: int):
    uv = mesh.uv
    screen = np.column_stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5, np.zeros(len(uv))])
    return rasterize(screen, mesh.triangles, size, size)


def _interp(frags, tex: np.ndarray, values: np.ndarray) -> np.ndarray:
    corner = frags.triangles[frags.triangle[tex]]
    b = frags.barycentric[tex]
    return np.einsum("kj,kjc->kc", b, values[corner])


def _hit(points, normals, depth, mask, visible_depth, max_offset, iterations: int = 8, min_facing: float = 0.2):
    """Displacement ``t`` along ``normals`` onto the depth map, and where it is valid (converged,
    within ``max_offset`` pixels, seen by the camera)."""
    h, w = depth.shape
    t = np.zeros(len(points))
    facing = -normals[:, 2] >= min_facing
    for _ in range(iterations):
        xy = points[:, :2] + t[:, None] * normals[:, :2]
        d = _sample(depth, xy)
        t = np.where(facing, (d - points[:, 2]) / np.minimum(normals[:, 2], -1e-6), 0.0)
    xy = points[:, :2] + t[:, None] * normals[:, :2]
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
    residual = np.abs(points[:, 2] + t * normals[:, 2] - _sample(depth, xy))
    ok = facing & inside & (np.abs(t) <= max_offset) & (residual <= 0.01 * max_offset)
    ok[ok] = _sample(mask.astype(np.float32), xy[ok], order=0) > 0.5
    front = _sample(visible_depth, points[:, :2], order=0)
    ok &= points[:, 2] <= front + 0.25 * max_offset
    return t, xy, ok


def bake_maps(mesh: Mesh, mirror: np.ndarray, surface: PixelSurface, photo: np.ndarray, albedo: np.ndarray,
              transform: ExportTransform, skin_colour: np.ndarray | None = None, size: int = 1024,
              max_offset_fraction: float = 0.03, colour_margin: float = 0.04) -> HeadMaps:
    """Bake displacement, normal, colour and albedo maps of the wrapped skin.

    Parameters
    ----------
    mesh : Mesh
        The wrapped skin in image space, with ``uv``.
    mirror : (n,) int64
        :func:`mirror_vertices` of the template skin.
    surface : PixelSurface
        The detailed face (depth, normals, mask).
    photo, albedo : (h, w, 3) float
        The photo and the de-lit albedo (same size as the surface).
    transform : ExportTransform
        The export transform the files use (the normal map's tangent frame lives there).
    skin_colour : (3,) float, optional
        Colour of texels neither seen nor mirrored (default: median of the seen ones).
    size : int
        Texels per side.
    max_offset_fraction : float
        Largest displacement kept, as a fraction of the head's diagonal: farther hits (grazing
        rays, the eye sockets and the mouth, which the photo's surface bridges) are not detail.
    colour_margin : float
        Colours are read from the photo straight under every texel the camera sees (front-most,
        facing it) inside the face mask, its holes filled and grown by this fraction of the
        head's diagonal (cheeks, nose sides, the lids over the eyes), not only where the depth
        map is hit.
    """
    v, tri = mesh.vertices, mesh.triangles
    normals = seam_normals(v, tri)
    frags = _texel_frags(mesh, size)
    tex = np.flatnonzero(frags.triangle.ravel() >= 0)
    tex2 = np.unravel_index(tex, (size, size))
    flat = type(frags)(frags.depth.reshape(-1), frags.triangle.reshape(-1), frags.barycentric.reshape(-1, 3), frags.triangles)
    p = _interp(flat, tex, v)
    n = _interp(flat, tex, normals)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    h, w = surface.shape
    zbuf = rasterize(v, tri, w, h, cull_backfaces=True).depth
    depth = np.where(surface.mask, np.nan_to_num(surface.depth, nan=0.0), 0.0)
    max_offset = max_offset_fraction * np.linalg.norm(np.ptp(v, axis=0))
    t, xy, ok = _hit(p, n, depth, surface.mask, zbuf, max_offset)

    displacement = np.zeros((size, size))
    displacement[tex2[0][ok], tex2[1][ok]] = t[ok]
    # tangent frame in export space, as the glTF writer computes it
    pe = transform.apply(v)
    ne = transform.apply_vectors(normals)
    ne /= np.maximum(np.linalg.norm(ne, axis=1, keepdims=True), 1e-12)
    tangents = vertex_tangents(pe, ne, mesh.uv, tri)
    tt = _interp(flat, tex, tangents[:, :3])
    sign = np.sign(_interp(flat, tex, tangents[:, 3:4])[:, 0])
    nn = _interp(flat, tex, ne)
    nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12)
    tt -= nn * np.einsum("ij,ij->i", tt, nn)[:, None]
    tt /= np.maximum(np.linalg.norm(tt, axis=1, keepdims=True), 1e-12)
    bb = np.cross(nn, tt) * np.where(sign == 0, 1.0, sign)[:, None]
    detail_n = np.stack([_sample(surface.normals[..., k], xy[ok]) for k in range(3)], axis=1)
    detail_n = transform.apply_vectors(detail_n)
    detail_n /= np.maximum(np.linalg.norm(detail_n, axis=1, keepdims=True), 1e-12)
    local = np.stack([np.einsum("ij,ij->i", detail_n, tt[ok]), np.einsum("ij,ij->i", detail_n, bb[ok]),
                      np.einsum("ij,ij->i", detail_n, nn[ok])], axis=1)
    normal = np.zeros((size, size, 3), np.float32)
    normal[...] = (0.5, 0.5, 1.0)
    normal[tex2[0][ok], tex2[1][ok]] = (local + 1) / 2

    # colours: seen texels, then their mirror points, then a local average into the skin colour
    pm = _interp(flat, tex, v[mirror])
    nm = _interp(flat, tex, normals[mirror])
    nm /= np.maximum(np.linalg.norm(nm, axis=1, keepdims=True), 1e-12)
    region = _colour_region(surface.mask, colour_margin * max_offset / max_offset_fraction)
    ok_c = _seen(p, n, zbuf, region, max_offset)
    ok_m = _seen(pm, nm, zbuf, region, max_offset) & ~ok_c
    xy, xy_m = p[:, :2], pm[:, :2]
    covered = frags.triangle >= 0
    seen = np.zeros((size, size), bool)
    seen[tex2[0][ok], tex2[1][ok]] = True
    seen_colour = np.zeros((size, size), bool)
    seen_colour[tex2[0][ok_c], tex2[1][ok_c]] = True
    maps = []
    for image in (photo, albedo):
        colour = np.zeros((size, size, 3), np.float32)
        have = np.zeros((size, size), np.float32)
        for where, at in ((ok_c, xy), (ok_m, xy_m)):
            c = np.stack([_sample(image[..., k], at[where]) for k in range(3)], axis=1)
            colour[tex2[0][where], tex2[1][where]] = c
            have[tex2[0][where], tex2[1][where]] = 1.0
        fill = np.median(colour[seen_colour], axis=0) if skin_colour is None or image is photo else np.asarray(skin_colour)
        if not seen_colour.any():
            fill = np.asarray(skin_colour if skin_colour is not None else (0.7, 0.55, 0.45), np.float32)
        maps.append(_fill(colour, have, fill, size))
    logger.info("baked %d x %d head maps: %.0f %% of the skin texels seen, %.0f %% mirrored", size, size,
                100 * ok.mean() if ok.size else 0, 100 * ok_m.mean() if ok_m.size else 0)
    return HeadMaps(displacement=displacement, normal=normal, color=maps[0], albedo=maps[1], seen=seen, covered=covered)


def _colour_region(mask: np.ndarray, margin: float) -> np.ndarray:
    """(h, w) bool: the face mask with its holes (eyes, mouth) filled, grown by ``margin`` px."""
    region = binary_fill_holes(mask).astype(np.uint8)
    r = max(int(round(margin)), 0)
    if r:
        region = cv2.dilate(region, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return region.astype(bool)


def _seen(points, normals, zbuf, region, tolerance, min_facing: float = 0.3) -> np.ndarray:
    """(k,) bool: points the camera sees (front-most, facing it) inside ``region``."""
    h, w = region.shape
    xy = points[:, :2]
    ok = (-normals[:, 2] >= min_facing) & (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
    ok[ok] = _sample(region.astype(np.float32), xy[ok], order=0) > 0.5
    ok[ok] &= points[ok, 2] <= _sample(zbuf, xy[ok], order=0) + 0.25 * tolerance
    return ok


def _fill(colour: np.ndarray, have: np.ndarray, fill: np.ndarray, size: int) -> np.ndarray:
    """Unknown texels: a wide normalised-convolution average of the known ones, fading into ``fill``."""
    # a wide blur: done on a grid 8x coarser (the same result within the blur's smoothness, 50x faster)
    small = max(size // 8, 8)
    sigma = small / 40
    low_have = cv2.resize(have, (small, small), interpolation=cv2.INTER_AREA)
    low_colour = cv2.resize(colour * have[..., None], (small, small), interpolation=cv2.INTER_AREA)
    weight = cv2.GaussianBlur(low_have, (0, 0), sigma)
    spread = cv2.GaussianBlur(low_colour, (0, 0), sigma) / np.maximum(weight, 1e-6)[..., None]
    weight = cv2.resize(weight, (size, size), interpolation=cv2.INTER_LINEAR)
    spread = cv2.resize(spread, (size, size), interpolation=cv2.INTER_LINEAR)
    alpha = np.clip(weight / 0.2, 0, 1)[..., None]
    out = alpha * spread + (1 - alpha) * np.asarray(fill, np.float32)
    return np.where(have[..., None] > 0, colour, out).astype(np.float32)


def apply_displacement(mesh: Mesh, displacement: np.ndarray) -> np.ndarray:
    """(n, 3) vertices moved along their normals by the map sampled at their ``uv`` (bilinear)."""
    size = displacement.shape[0]
    col = mesh.uv[:, 0] * size - 0.5
    row = (1.0 - mesh.uv[:, 1]) * size - 0.5
    d = map_coordinates(displacement, [row, col], order=1, mode="nearest")
    return mesh.vertices + d[:, None] * seam_normals(mesh.vertices, mesh.triangles)
