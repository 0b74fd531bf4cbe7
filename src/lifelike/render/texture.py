"""Textures on rasterised meshes: bilinear sampling, tangent frames from UVs, tangent-space normal maps.

What a scanned head needs to be rendered with its own colour and normal maps (the wrinkle benchmark on
a real scan, ``benchmarks/wrinkles_scan.py``): per-pixel UVs come from :func:`lifelike.render.interpolate`,
:func:`sample` reads a map at them, :func:`tangent_frames` builds the per-vertex tangent basis from the
UV derivatives of each triangle (accumulated per vertex, Gram-Schmidt against the normal, handedness
kept), and :func:`decode_normal_map` turns an 8-bit map into unit tangent-space vectors.

UV convention: ``u`` right and ``v`` *down* from the image's top-left corner (as
:func:`lifelike.io.gltf.read_glb` returns glTF texture coordinates), so texel row ``v * rows``.
"""

from __future__ import annotations

import numpy as np
from lifelike.vectors import unit_rows

__all__ = ["sample", "tangent_frames", "decode_normal_map", "perturb_normals"]


def sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear look-up of ``image (H, W[, C])`` at ``uv (..., 2)`` (u right, v down, [0, 1]; clamped).

    Texel ``(i, j)`` has its centre at ``((j + 0.5) / W, (i + 0.5) / H)``.
    """
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape[:2]
    uv = np.asarray(uv, dtype=np.float64)
    x = np.clip(uv[..., 0] * w - 0.5, 0.0, w - 1.0)
    y = np.clip(uv[..., 1] * h - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), w - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2)
    fx, fy = x - x0, y - y0
    if img.ndim == 3:
        fx, fy = fx[..., None], fy[..., None]
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def tangent_frames(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                   normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex unit tangents ``T`` (direction of increasing ``u``) and handedness signs.

    Per triangle, ``dP = T du + B' dv`` over two edges is solved for the surface directions of
    ``u`` and ``v``; they are accumulated per vertex (weighted by the triangle's area in 3-D), ``T``
    is made orthogonal to the vertex normal (Gram-Schmidt) and the sign is that of
    ``(N x T) . B'`` (mirrored UV islands get -1). The bitangent of a tangent-space map whose
    green channel points along *decreasing* ``v`` (up in the image, the OpenGL convention) is
    ``-sign * (N x T)`` in this module's v-down UVs; :func:`perturb_normals` applies it.

    Returns
    -------
    tangents : (n, 3) float64
        Unit, orthogonal to ``normals`` (0 for vertices whose triangles have degenerate UVs).
    sign : (n,) float64
        +1 or -1.
    """
    v = np.asarray(vertices, np.float64)
    t = np.asarray(triangles, np.int64)
    uv = np.asarray(uv, np.float64)
    n = unit_rows(np.asarray(normals, np.float64))
    e1, e2 = v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]
    d1, d2 = uv[t[:, 1]] - uv[t[:, 0]], uv[t[:, 2]] - uv[t[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-14
    r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)[:, None]
    # normalised per-triangle directions, weighted by area, so a stretched UV triangle does not dominate
    tu = unit_rows((e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r) * area
    tv = unit_rows((e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r) * area
    acc_u = np.zeros_like(v)
    acc_v = np.zeros_like(v)
    for k in range(3):
        np.add.at(acc_u, t[:, k], tu)
        np.add.at(acc_v, t[:, k], tv)
    tangent = unit_rows(acc_u - n * np.sum(acc_u * n, axis=1, keepdims=True))
    sign = np.where(np.sum(np.cross(n, tangent) * acc_v, axis=1) < 0.0, -1.0, 1.0)
    return tangent, sign


def decode_normal_map(rgb: np.ndarray, *, green_up: bool = True) -> np.ndarray:
    """Unit tangent-space vectors ``(H, W, 3)`` of an 8-bit (or [0, 1] float) normal map.

    ``n = 2 c - 1`` per channel (x along ``u``, y along the bitangent, z out of the surface). With
    ``green_up`` (OpenGL) y points up the texture image (decreasing ``v``); without it (DirectX) down.
    """
    c = np.asarray(rgb, np.float64)
    if c.dtype.kind in "ui" or c.max() > 1.0:
        c = c / 255.0
    n = 2.0 * c[..., :3] - 1.0
    if not green_up:
        n[..., 1] = -n[..., 1]
    return unit_rows(n)


def perturb_normals(normal: np.ndarray, tangent: np.ndarray, sign: np.ndarray, mapped: np.ndarray) -> np.ndarray:
    """World normals ``(..., 3)`` of tangent-space vectors ``mapped`` (OpenGL: y = up the image).

    ``normal``, ``tangent`` (re-orthogonalised here) and ``sign`` are the interpolated frame at each
    pixel (:func:`tangent_frames`); the bitangent along decreasing ``v`` is ``-sign (N x T)``.
    """
    nn = unit_rows(normal)
    tt = unit_rows(tangent - nn * np.sum(tangent * nn, axis=-1, keepdims=True))
    bb = -np.asarray(sign)[..., None] * np.cross(nn, tt)
    out = mapped[..., 0:1] * tt + mapped[..., 1:2] * bb + mapped[..., 2:3] * nn
    return unit_rows(out)
