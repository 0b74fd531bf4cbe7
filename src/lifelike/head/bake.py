"""Bake the person's detail and colour into the template's UV space.

Every texel of the skin's UV layout is rasterised (:func:`texel_samples`: triangle and
barycentrics per texel), which gives its point ``P`` and unit normal ``N`` on the wrapped head (in
the photo's mouth pose). The detailed surface of chapter 2 is a depth map ``D(x, y)`` in an
orthographic view, so the displacement ``t`` with ``P + t N`` on it solves
``P_z + t N_z = D(P_xy + t N_xy)``: a fixed-point iteration, then the root nearest the texel where
that failed (:func:`_nearest_root`); a hit counts if the texel is the front-most layer at its
pixel and the ray crosses no step of the depth map (:func:`depth_steps`: an upper lip over the
lower, a slit into the mouth) and stays in the face. The tangent-space normal map is the detailed
normal (Eq. (2.8)'s surface) at that point in the texel's (T, B, N) frame, built as the glTF
writer builds it (:func:`lifelike.io.gltf.vertex_tangents` in export space); both maps get a
gutter round the UV islands. Colour (the photo) and albedo (the de-lit ``rho`` of Eq. (2.1)) are
read where the camera sees the texel inside the face, then at the texel's mirror point (the
template is left-right symmetric), and the rest is filled on the surface
(:class:`~lifelike.head.texels.MeshFill`), each layer feathered into the next.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_fill_holes, map_coordinates
from scipy.spatial import cKDTree

from lifelike.face.regions import grow_mask as _within
from lifelike.head.texels import MeshFill, TexelSamples, pad_gutter, texel_samples
from lifelike.head.wrap import _sample
from lifelike.io.gltf import vertex_tangents
from lifelike.io.units import ExportTransform
from lifelike.render.raster import rasterize, vertex_normals
from lifelike.types import Mesh, PixelSurface

__all__ = ["HeadMaps", "TexelSamples", "bake_maps", "apply_displacement", "depth_steps", "mirror_vertices",
           "seam_normals", "texel_samples"]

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


def depth_steps(depth: np.ndarray, mask: np.ndarray, normals: np.ndarray, jump: float = 1.0) -> np.ndarray:
    """(h, w) bool: pixels on either side of a *step* of the depth map, and outside the mask.

    The detailed surface is a height field ``z = D(x, y)`` whose unit normals ``n`` (facing the
    camera, ``n_z < 0``) give its slope ``D_x = -n_x / n_z``, ``D_y = -n_y / n_z``. Between two
    neighbouring pixels the depth changes by about the mean slope; where it changes by more than
    ``jump + |slope| / 2`` pixels the two pixels lie on different layers (an upper lip over the
    lower one, an eyelid over its socket, a slit seen through to the back of the mouth) and a bake
    ray that crosses there, or a bilinear lookup that mixes them, lands on the wrong layer.
    """
    nz = np.minimum(np.nan_to_num(normals[..., 2], nan=-1.0), -0.05)
    slope = [np.clip(-np.nan_to_num(normals[..., k]) / nz, -20, 20) for k in (1, 0)]  # D_y, D_x
    blocked = ~mask.copy()
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(1, None), slice(None, -1)
        a, b = tuple(a), tuple(b)
        predicted = 0.5 * (slope[axis][a] + slope[axis][b])
        step = np.abs(depth[a] - depth[b] - predicted) > jump + 0.5 * np.abs(predicted)
        step &= mask[a] & mask[b]
        blocked[a] |= step
        blocked[b] |= step
    return blocked


def _crosses(start: np.ndarray, end: np.ndarray, blocked: np.ndarray, spacing: float = 0.5) -> np.ndarray:
    """(k,) bool: the image segments ``start -> end`` (pixels) touch a ``blocked`` pixel with the
    2 x 2 footprint of a bilinear lookup anywhere along them."""
    h, w = blocked.shape
    foot = blocked.copy()
    foot[:-1] |= blocked[1:]
    foot[:, :-1] |= foot[:, 1:]
    length = np.linalg.norm(end - start, axis=1)
    steps = int(np.ceil(length.max() / spacing)) + 1 if len(length) else 1
    out = np.zeros(len(start), bool)
    for f in np.linspace(0.0, 1.0, max(steps, 2)):
        xy = np.floor(start + f * (end - start)).astype(np.int64)
        xy[:, 0] = xy[:, 0].clip(0, w - 1)
        xy[:, 1] = xy[:, 1].clip(0, h - 1)
        out |= foot[xy[:, 1], xy[:, 0]]
    return out


def _nearest_root(points, normals, depth, t, reach: float, samples: int = 16, bisections: int = 10):
    """The root of ``f(s) = P_z + s N_z - D(P_xy + s N_xy)`` nearest to ``s = 0``.

    The fixed-point iteration can settle on a far root where the ray runs nearly along the surface
    (a mouth corner, the side of the nose); this scans ``[-r, r]`` (``r = max(|t|, reach)``) on both
    sides of the texel and bisects the first sign change, keeping ``t`` where there is none.
    """
    def f(s):
        return points[:, 2] + s * normals[:, 2] - _sample(depth, points[:, :2] + s[:, None] * normals[:, :2])

    r = np.maximum(np.abs(t), reach)
    f0 = f(np.zeros(len(t)))
    best = np.full(len(t), np.inf)
    lo_best, hi_best = np.zeros(len(t)), np.zeros(len(t))
    for side in (1.0, -1.0):
        prev_s, prev_f = np.zeros(len(t)), f0
        found = np.zeros(len(t), bool)
        for j in range(1, samples + 1):
            s = side * r * j / samples
            fs = f(s)
            new = ~found & (np.sign(fs) != np.sign(prev_f)) & (np.abs(s) < best)
            best[new], lo_best[new], hi_best[new] = np.abs(s[new]), prev_s[new], s[new]
            found |= new
            prev_s, prev_f = s, fs
    hit = np.isfinite(best)
    lo, hi = lo_best[hit], hi_best[hit]
    sub = points[hit], normals[hit]
    f_lo = sub[0][:, 2] + lo * sub[1][:, 2] - _sample(depth, sub[0][:, :2] + lo[:, None] * sub[1][:, :2])
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        fm = sub[0][:, 2] + mid * sub[1][:, 2] - _sample(depth, sub[0][:, :2] + mid[:, None] * sub[1][:, :2])
        left = np.sign(fm) == np.sign(f_lo)
        lo, f_lo = np.where(left, mid, lo), np.where(left, fm, f_lo)
        hi = np.where(left, hi, mid)
    out = t.copy()
    out[hit] = 0.5 * (lo + hi)
    out[f0 == 0] = 0.0
    return out


def _unoccluded(points: np.ndarray, normals: np.ndarray, zbuf: np.ndarray) -> np.ndarray:
    """(k,) bool: points of the rasterised mesh that are its front-most layer at their pixel.

    ``zbuf`` is that mesh's own depth buffer, read at the nearest pixel centre (at most 0.71 px
    away), so a visible point can differ from it by its slope times 0.71 px; anything farther
    behind is another layer (the lower lip under the upper one).
    """
    h, w = zbuf.shape
    xy = np.rint(points[:, :2]).astype(np.int64)
    xy[:, 0] = xy[:, 0].clip(0, w - 1)
    xy[:, 1] = xy[:, 1].clip(0, h - 1)
    slope = np.linalg.norm(normals[:, :2], axis=1) / np.maximum(-normals[:, 2], 0.05)
    return points[:, 2] <= zbuf[xy[:, 1], xy[:, 0]] + 0.25 + 0.75 * slope


def _hit(points, normals, depth, blocked, visible_depth, max_offset, iterations: int = 8, min_facing: float = 0.2):
    """Displacement ``t`` along ``normals`` onto the depth map, and where it is valid.

    A fixed-point iteration, then, where it did not converge or settled on a root much farther
    than the depth map's gap straight along the view ray, the root nearest the texel
    (:func:`_nearest_root`). Valid: converged, within ``max_offset`` pixels, the texel seen by the
    camera, and the ray from the texel to the hit crossing no step of the depth map
    (:func:`depth_steps`) nor leaving the face mask.
    """
    t = np.zeros(len(points))
    xy = points[:, :2].copy()
    ok = -normals[:, 2] >= min_facing
    ok[ok] = _inside(points[ok, :2], depth.shape)
    # only texels within reach of the face can hit it (most of the head is not)
    reach = _within(~blocked, int(np.ceil(max_offset)) + 1)
    ok[ok] = _sample(reach.astype(np.float32), points[ok, :2], order=0) > 0.5
    if ok.any():
        t[ok], xy[ok], ok[ok] = _hit_facing(points[ok], normals[ok], depth, blocked, visible_depth, max_offset, iterations)
    return t, xy, ok


def _inside(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return (xy[:, 0] >= 0) & (xy[:, 0] <= shape[1] - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= shape[0] - 1)


def _hit_facing(points, normals, depth, blocked, visible_depth, max_offset, iterations):
    """:func:`_hit` on texels that face the camera inside the image."""
    t = np.zeros(len(points))
    for _ in range(iterations):
        d = _sample(depth, points[:, :2] + t[:, None] * normals[:, :2])
        t = (d - points[:, 2]) / np.minimum(normals[:, 2], -1e-6)
    t = np.clip(t, -2 * max_offset, 2 * max_offset)
    # the depth map's distance straight along the view ray bounds the distance to the surface,
    # which is at most |t|: a much longer normal ray grazes the surface and lands on another
    # part of it (a lip over the mouth corner), not on the detail above the texel
    gap = np.abs(points[:, 2] - _sample(depth, points[:, :2]))

    def settled(t):
        xy = points[:, :2] + t[:, None] * normals[:, :2]
        residual = np.abs(points[:, 2] + t * normals[:, 2] - _sample(depth, xy))
        return (residual <= 0.01 * max_offset) & (np.abs(t) <= 2 * gap + 0.5), xy

    good, xy = settled(t)
    retry = ~good  # not converged, or a far root: scan for the nearest one
    t[retry] = _nearest_root(points[retry], normals[retry], depth, t[retry], 0.25 * max_offset)
    again, xy_again = settled(t)
    good[retry], xy[retry] = again[retry], xy_again[retry]
    ok = good & _inside(xy, depth.shape) & (np.abs(t) <= max_offset)
    ok[ok] = _unoccluded(points[ok], normals[ok], visible_depth)
    ok[ok] = ~_crosses(points[ok, :2], xy[ok], blocked)
    return t, xy, ok


def bake_maps(mesh: Mesh, mirror: np.ndarray, surface: PixelSurface, photo: np.ndarray, albedo: np.ndarray,
              transform: ExportTransform, skin_colour: np.ndarray | None = None, size: int = 1024,
              max_offset_fraction: float = 0.03, colour_margin: float = 0.04, gutter: int | None = None,
              feather: float = 1 / 64, exclude: np.ndarray | None = None,
              scalp: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> HeadMaps:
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
    feather : float
        Seen colours within this fraction of ``size`` texels of an unseen one blend into the fill
        (:class:`lifelike.head.texels.MeshFill`).
    gutter : int, optional
        Texels outside the UV islands that take the nearest island texel's displacement and normal
        (:func:`lifelike.head.texels.pad_gutter`; default ``size // 128``), so bilinear lookups at
        the islands' borders and seams read the island.
    exclude : (h, w) bool, optional
        Photo pixels not to read colours from (not skin: background, stray hair;
        :func:`lifelike.head.texture.clean_texture`): their texels are filled on the surface.
    scalp : ((n,) weights, (3,) colour, (3,) albedo[, shading]), optional
        A hair cap: the surface fill tends to ``colour`` (``albedo`` in the albedo map) instead of
        the skin colour in proportion to each vertex's weight (:func:`lifelike.head.texture.scalp_weights`);
        ``shading``, a function of the :class:`~lifelike.head.texels.TexelSamples`, gives the cap's
        lightness per texel (:func:`lifelike.head.texture.hair_cap_shading`).
    """
    v, tri = mesh.vertices, mesh.triangles
    normals = seam_normals(v, tri)
    samples = texel_samples(mesh, size)
    p = samples.interpolate(v)
    n = samples.interpolate(normals)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    h, w = surface.shape
    zbuf = rasterize(v, tri, w, h, cull_backfaces=True).depth
    depth = np.where(surface.mask, np.nan_to_num(surface.depth, nan=0.0), 0.0)
    max_offset = max_offset_fraction * np.linalg.norm(np.ptp(v, axis=0))
    blocked = depth_steps(depth, surface.mask, surface.normals)
    t, xy, ok = _hit(p, n, depth, blocked, zbuf, max_offset)
    displacement = np.zeros((size, size))
    displacement[samples.rows[ok], samples.cols[ok]] = t[ok]
    normal = _normal_map(mesh, normals, samples, ok, xy[ok], surface.normals, transform)

    # colours: seen texels, then their mirror points, then a local average into the skin colour
    region = _colour_region(surface.mask, colour_margin * max_offset / max_offset_fraction)
    views = _colour_views(samples, v, normals, mirror, (p, n), zbuf, region, exclude)
    (ok_c, _), (ok_mirror, _) = views
    color, albedo_map = _colour_maps((photo, albedo), views, MeshFill(v, tri, samples), skin_colour, feather * size,
                                     scalp)
    logger.info("baked %d x %d head maps: %.0f %% of the skin texels seen, %.0f %% mirrored", size, size,
                100 * ok.mean() if ok.size else 0, 100 * (ok_mirror & ~ok_c).mean() if ok.size else 0)
    seen = np.zeros((size, size), bool)
    seen[samples.rows[ok], samples.cols[ok]] = True
    gutter = max(size // 128, 1) if gutter is None else gutter
    displacement, normal = pad_gutter([displacement, normal], samples.covered, gutter)
    return HeadMaps(displacement=displacement, normal=normal, color=color, albedo=albedo_map, seen=seen,
                    covered=samples.covered)


def _normal_map(mesh: Mesh, normals: np.ndarray, samples: TexelSamples, ok: np.ndarray, hit_xy: np.ndarray,
                detail_normals: np.ndarray, transform: ExportTransform) -> np.ndarray:
    """(S, S, 3) float32 tangent-space normal map: the detailed normal at each hit ``hit_xy`` (the
    texels ``ok``) in the texel's (T, B, N) frame, (0.5, 0.5, 1) elsewhere.

    The frame is the one the glTF writer computes, in export space, so a viewer's normal mapping
    undoes it exactly.
    """
    v, tri = mesh.vertices, mesh.triangles
    ne = transform.apply_vectors(normals)
    ne /= np.maximum(np.linalg.norm(ne, axis=1, keepdims=True), 1e-12)
    tangents = vertex_tangents(transform.apply(v), ne, mesh.uv, tri)
    tt = samples.interpolate(tangents[:, :3], ok)
    sign = np.sign(samples.interpolate(tangents[:, 3:4], ok)[:, 0])
    nn = samples.interpolate(ne, ok)
    nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12)
    tt -= nn * np.einsum("ij,ij->i", tt, nn)[:, None]
    tt /= np.maximum(np.linalg.norm(tt, axis=1, keepdims=True), 1e-12)
    bb = np.cross(nn, tt) * np.where(sign == 0, 1.0, sign)[:, None]
    detail_n = np.stack([_sample(detail_normals[..., k], hit_xy) for k in range(3)], axis=1)
    detail_n = transform.apply_vectors(detail_n)
    detail_n /= np.maximum(np.linalg.norm(detail_n, axis=1, keepdims=True), 1e-12)
    local = np.stack([np.einsum("ij,ij->i", detail_n, tt), np.einsum("ij,ij->i", detail_n, bb),
                      np.einsum("ij,ij->i", detail_n, nn)], axis=1)
    size = samples.covered.shape[0]
    normal = np.zeros((size, size, 3), np.float32)
    normal[...] = (0.5, 0.5, 1.0)
    normal[samples.rows[ok], samples.cols[ok]] = (local + 1) / 2
    return normal


def _colour_views(samples: TexelSamples, v: np.ndarray, normals: np.ndarray, mirror: np.ndarray, at_texels,
                  zbuf: np.ndarray, region: np.ndarray, exclude: np.ndarray | None):
    """``((where, xy), (where, xy))``: the texels whose colour the camera sees inside ``region``
    (``at_texels``: their points and normals), then those whose mirror point it sees, and where
    each is in the photo; pixels ``exclude`` selects (not skin) are read by neither."""
    p, n = at_texels
    ok_c = _seen(p, n, zbuf, region)
    pm = samples.interpolate(v[mirror])
    nm = samples.interpolate(normals[mirror])
    nm /= np.maximum(np.linalg.norm(nm, axis=1, keepdims=True), 1e-12)
    ok_mirror = _seen(pm, nm, zbuf, region)
    xy, xy_m = p[:, :2], pm[:, :2]
    if exclude is not None and exclude.any():
        skin_px = (~exclude).astype(np.float32)
        ok_c[ok_c] = _sample(skin_px, xy[ok_c], order=0) > 0.5
        ok_mirror[ok_mirror] = _sample(skin_px, xy_m[ok_mirror], order=0) > 0.5
    return (ok_c, xy), (ok_mirror, xy_m)


def _colour_maps(images, views, fill_graph: MeshFill, skin_colour, feather: float, scalp) -> list[np.ndarray]:
    """The colour and albedo maps of ``images`` (photo, albedo): read at the texels each of
    ``views`` (``(where, xy)``: the texels seen, then their mirror points) selects, in that order,
    and filled on the surface (:class:`lifelike.head.texels.MeshFill`) where neither sees."""
    (ok_c, _), _ = views
    maps = []
    shading = 1.0
    if scalp is not None and len(scalp) > 3:  # per texel: the streaks are finer than the vertices
        shading = scalp[3](fill_graph.samples)[:, None]
    for k_image, image in enumerate(images):
        layers = [(np.stack([_sample(image[..., k], at[where]) for k in range(3)], axis=1), where)
                  for where, at in views]
        fill = np.median(layers[0][0], axis=0) if skin_colour is None or k_image == 0 else np.asarray(skin_colour)
        if not ok_c.any():
            fill = np.asarray(skin_colour if skin_colour is not None else (0.7, 0.55, 0.45), np.float32)
        cap = None if scalp is None else (scalp[0], np.asarray(scalp[1 + k_image], np.float64) * shading)
        maps.append(fill_graph.fill(layers, fill, feather, cap=cap))
    return maps


def _colour_region(mask: np.ndarray, margin: float) -> np.ndarray:
    """(h, w) bool: the face mask with its holes (eyes, mouth) filled, grown by ``margin`` px."""
    return _within(binary_fill_holes(mask), max(int(round(margin)), 0))


def _seen(points, normals, zbuf, region, min_facing: float = 0.3) -> np.ndarray:
    """(k,) bool: points the camera sees (front-most, facing it) inside ``region``."""
    h, w = region.shape
    xy = points[:, :2]
    ok = (-normals[:, 2] >= min_facing) & (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
    ok[ok] = _sample(region.astype(np.float32), xy[ok], order=0) > 0.5
    ok[ok] = _unoccluded(points[ok], normals[ok], zbuf)
    return ok


def apply_displacement(mesh: Mesh, displacement: np.ndarray) -> np.ndarray:
    """(n, 3) vertices moved along their normals by the map sampled at their ``uv`` (bilinear)."""
    size = displacement.shape[0]
    col = mesh.uv[:, 0] * size - 0.5
    row = (1.0 - mesh.uv[:, 1]) * size - 0.5
    d = map_coordinates(displacement, [row, col], order=1, mode="nearest")
    return mesh.vertices + d[:, None] * seam_normals(mesh.vertices, mesh.triangles)
