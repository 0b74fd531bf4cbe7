"""Maps and pictures of a detail result: what game engines import and what a person looks at.

* :func:`displacement_map` - 16-bit displacement along the normal in the grid mesh's UV space.
* :func:`normal_map` - tangent-space normal map (glTF/MikkTSpace convention: +X = +U, +Y = +V,
  B = N x T) in the same UV space.
* :func:`wrinkle_picture` - each cluster in its own colour with its fitted curve (Fig. 2.2).
* :func:`side_by_side` - coarse and detailed surface shaded under the same light.

The pixel-aligned grid mesh (:func:`lifelike.face.coarse.grid_mesh`) has ``uv = pixel / size`` with
v up, which glTF stores flipped: its UV image *is* the photo's pixel grid, so these maps are
image-aligned arrays, row 0 at the top.
"""

from __future__ import annotations

import cv2
import numpy as np

from lifelike.detail._shading import gradients_from_normals
from lifelike.detail.recover import DetailResult
from lifelike.face.coarse import grid_mesh
from lifelike.render.raster import render_normals, vertex_normals
from lifelike.render.sh import directional_light, shading
from lifelike.types import PixelSurface

__all__ = ["displacement_map", "normal_map", "wrinkle_picture", "side_by_side", "render_views"]


def displacement_map(result: DetailResult, surface: PixelSurface) -> tuple[np.ndarray, float]:
    """16-bit displacement along the normal (positive = outward), 32768 = no displacement.

    Returns
    -------
    image : (h, w) uint16
    scale : float
        Pixel units per count: ``height = (value - 32768) * scale`` (the exporter converts pixels to
        metres with its unit scale).
    """
    nz = np.abs(surface.normals[..., 2])
    height = -result.displacement * nz  # along the outward normal: a furrow is negative
    peak = float(np.max(np.abs(height))) if height.size else 0.0
    scale = max(peak, 1e-6) / 32000.0
    img = np.clip(np.round(32768 + height / scale), 0, 65535).astype(np.uint16)
    img[~surface.mask] = 32768
    return img, scale


def normal_map(result: DetailResult, surface: PixelSurface) -> np.ndarray:
    """Tangent-space normal map ``(h, w, 3)`` uint8 of the detailed normals on the coarse surface.

    Tangent ``T`` = direction of increasing u on the coarse surface (+x), ``N`` the coarse normal,
    ``B = N x T`` (increasing v = up). Flat (128, 128, 255) off the face and where nothing changed.
    """
    n0 = surface.normals
    p0, _ = gradients_from_normals(n0)
    t = np.stack([np.ones_like(p0), np.zeros_like(p0), p0], axis=-1)
    t -= np.sum(t * n0, axis=-1, keepdims=True) * n0
    t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-12)
    b = np.cross(n0, t)
    n = result.normals
    local = np.stack([np.sum(n * t, -1), np.sum(n * b, -1), np.sum(n * n0, -1)], axis=-1)
    local[~surface.mask] = (0.0, 0.0, 1.0)
    return np.clip(np.round((local * 0.5 + 0.5) * 255), 0, 255).astype(np.uint8)


def wrinkle_picture(photo_pixels: np.ndarray, result: DetailResult, *, crop: bool = True) -> np.ndarray:
    """The photo, dimmed, with each wrinkle's pixels in its own colour and its fitted curve (Fig. 2.2).

    Returns
    -------
    (h', w', 3) uint8 RGB (cropped to the wrinkles' box plus a margin when ``crop``).
    """
    base = (np.clip(photo_pixels, 0, 1) * 255 * 0.55).astype(np.uint8).copy()
    k = max(len(result.wrinkles), 1)
    hues = (np.arange(k) * 0.61803 % 1.0 * 179).astype(np.uint8)
    colours = cv2.cvtColor(np.stack([hues, np.full(k, 220, np.uint8), np.full(k, 255, np.uint8)], -1)[None],
                           cv2.COLOR_HSV2RGB)[0]
    thickness = max(1, int(round(max(photo_pixels.shape[:2]) / 700)))
    for w, colour in zip(result.wrinkles, colours):
        base[w.pixels[:, 1], w.pixels[:, 0]] = colour
    for w, colour in zip(result.wrinkles, colours):
        curve = np.round(w.curve()).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(base, [curve], False, (255, 255, 255), thickness + 1, cv2.LINE_AA)
        cv2.polylines(base, [curve], False, tuple(int(c) for c in colour), thickness, cv2.LINE_AA)
    if crop and result.wrinkles:
        pts = np.concatenate([w.pixels for w in result.wrinkles])
        m = int(0.05 * max(base.shape[:2]))
        x0, y0 = np.maximum(pts.min(axis=0) - m, 0)
        x1, y1 = pts.max(axis=0) + m
        base = base[y0:y1 + 1, x0:x1 + 1]
    return base


def side_by_side(result: DetailResult, surface: PixelSurface, coefficients: np.ndarray, *,
                 grey: float = 0.7) -> np.ndarray:
    """Coarse (left) and detailed (right) surface, grey albedo, the same SH light, cropped to the face.

    Returns
    -------
    (h', 2 w', 3) uint8 RGB
    """
    mask = surface.mask
    out = []
    for normals in (surface.normals, result.normals):
        img = np.zeros(mask.shape + (3,))
        img[mask] = grey * shading(normals[mask], coefficients) / max(float(np.max(shading(surface.normals[mask], coefficients))), 1e-6)
        out.append(img)
    rows, cols = np.nonzero(mask)
    sl = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1)) if rows.size else (slice(None), slice(None))
    pair = np.concatenate([out[0][sl], out[1][sl]], axis=1)
    return (np.clip(pair, 0, 1) * 255).astype(np.uint8)


def render_views(depth: np.ndarray, surface: PixelSurface, *, yaws=(0.0, 60.0), stride: int = 1,
                 size: int = 700, light_direction=(-0.4, -0.35, -0.85)) -> list[np.ndarray]:
    """Grey renders of a depth surface's *geometry* (normals from its triangles) turned by ``yaws``.

    ``depth`` is the coarse or the detailed depth; the grid mesh is rotated about the vertical axis
    through the face's centre and lit from ``light_direction`` (image space; default front-left;
    ``(0, -0.9, -0.3)`` grazes from above, where horizontal furrows show most), so relief shows
    only if it is in the vertices. Returns one ``(size', size', 3)`` uint8 image per yaw (degrees).
    """
    mesh = grid_mesh(PixelSurface(depth=depth, normals=surface.normals, mask=surface.mask), stride=stride)
    v = mesh.vertices
    centre = np.nanmean(v, axis=0)
    light = directional_light(light_direction, colour=0.8, ambient=0.2)
    out = []
    for yaw in yaws:
        a = np.deg2rad(yaw)
        rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        w = (v - centre) @ rot.T
        span = np.ptp(w[:, :2], axis=0).max()
        screen = w * (0.9 * size / span)
        screen[:, :2] += size / 2
        frags, normals = render_normals(screen, mesh.triangles, size, size,
                                        normals=vertex_normals(screen, mesh.triangles))
        img = np.zeros((size, size, 3))
        m = frags.mask
        img[m] = shading(normals[m], light)
        out.append((np.clip(img, 0, 1) * 255).astype(np.uint8))
    return out
