"""Hair cards: each strand as a thin ribbon mesh with UVs, for engines that ignore line primitives.

A card follows its strand's points; at each point it spans the strand's width across the strand,
in the plane facing the camera (the ribbon's normal is as close to -z as the strand allows), so
seen from the front it covers what the strand's projection covers. ``u`` runs across the card
(0..1), ``v`` from the root (0) to the tip (1): a hair texture with alpha maps onto it.
"""

from __future__ import annotations

import numpy as np

from lifelike.types import Mesh, Strands

__all__ = ["hair_cards"]


def hair_cards(strands: Strands, *, min_width: float = 0.0) -> Mesh:
    """Ribbons along strands (two vertices per strand point, two triangles per segment).

    Parameters
    ----------
    strands : Strands
    min_width : float
        Widths below this (the tapered tips) are raised to it, so no card collapses to a line.

    Returns
    -------
    Mesh
        ``2 P`` vertices, ``2 (P - S)`` triangles, with normals and UVs, image space.
    """
    pts = np.asarray(strands.points, float)
    counts = np.asarray(strands.counts, np.int64)
    if pts.shape[0] == 0:
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros((0, 2)))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    strand_of = np.repeat(np.arange(counts.size), counts)
    index_in = np.arange(pts.shape[0]) - starts[strand_of]
    last = index_in == counts[strand_of] - 1
    first = index_in == 0
    # Tangents by central differences inside a strand, one-sided at its ends.
    nxt = np.where(last, np.arange(pts.shape[0]), np.arange(pts.shape[0]) + 1)
    prv = np.where(first, np.arange(pts.shape[0]), np.arange(pts.shape[0]) - 1)
    tangent = pts[nxt] - pts[prv]
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    view = np.array([0.0, 0.0, -1.0])
    side = np.cross(tangent, view)
    weak = np.linalg.norm(side, axis=1) < 1e-6
    side[weak] = np.cross(tangent[weak], [0.0, 1.0, 0.0])
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    half = 0.5 * np.maximum(np.asarray(strands.widths, float), min_width)[:, None]
    left, right = pts - half * side, pts + half * side
    vertices = np.empty((2 * pts.shape[0], 3))
    vertices[0::2], vertices[1::2] = left, right
    normal = np.cross(side, tangent)
    normal *= np.where(normal[:, 2:3] > 0, -1.0, 1.0)  # toward the camera
    normals = np.repeat(normal, 2, axis=0)
    v = index_in / np.maximum(counts[strand_of] - 1, 1)
    uv = np.empty((2 * pts.shape[0], 2))
    uv[0::2, 0], uv[1::2, 0] = 0.0, 1.0
    uv[0::2, 1] = uv[1::2, 1] = v
    seg = np.nonzero(~last)[0]
    a, b = 2 * seg, 2 * seg + 1
    c, d = 2 * (seg + 1), 2 * (seg + 1) + 1
    tris = np.concatenate([np.stack([a, c, b], axis=1), np.stack([b, c, d], axis=1)])
    # Wind toward the camera (negative signed area as displayed, see lifelike.types.Mesh).
    p0, p1, p2 = (vertices[tris[:, i]] for i in range(3))
    facing = np.cross(p1 - p0, p2 - p0) @ view
    tris[facing < 0] = tris[facing < 0][:, [0, 2, 1]]
    return Mesh(vertices=vertices, triangles=tris.astype(np.int64), normals=normals, uv=uv)
