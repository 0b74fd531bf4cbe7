"""The skin's texels as points on the mesh, and the fill of the texels the photo does not see.

:func:`texel_samples` rasterises a mesh's UV layout (triangle and barycentrics per texel);
:class:`MeshFill` fills unseen colours on the surface, seamless across the UV seams, and
:func:`pad_gutter` grows the islands' borders (:func:`lifelike.head.bake.bake_maps` uses all three).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from lifelike.render.raster import rasterize
from lifelike.types import Mesh

__all__ = ["TexelSamples", "texel_samples", "MeshFill", "pad_gutter"]


@dataclass(frozen=True)
class TexelSamples:
    """The texels a mesh's UV layout covers, as points on the mesh.

    Attributes
    ----------
    rows, cols : (k,) int64
        Texel of each sample (row 0 at ``v = 1``).
    triangle : (k,) int64
        Triangle of the mesh under the texel centre.
    barycentric : (k, 3) float64
    covered : (S, S) bool
    weights : (k, n) scipy.sparse.csr_matrix
        The barycentric weights of each sample on the mesh's vertices.
    """

    rows: np.ndarray
    cols: np.ndarray
    triangle: np.ndarray
    barycentric: np.ndarray
    covered: np.ndarray
    weights: sp.csr_matrix

    def interpolate(self, values: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
        """(k, c): per-vertex ``values (n, c)`` at every sample, or at the samples ``where`` selects."""
        return (self.weights if where is None else self.weights[where]) @ values


_SAMPLES: dict = {}  # (size, digest of the layout) -> TexelSamples: every head has the template's UVs


def texel_samples(mesh: Mesh, size: int) -> TexelSamples:
    """Rasterise ``mesh``'s UV layout (:func:`lifelike.render.raster.rasterize` in UV space) into
    ``size x size`` texels: which triangle and barycentrics each covered texel centre has.

    Depends on the UVs and triangles only, which every wrapped head shares with the template, so
    the last few layouts are kept (1.2 s a head at 2048 after the first).
    """
    digest = hashlib.sha1(np.ascontiguousarray(mesh.uv, np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.triangles, np.int64).tobytes())
    key = (size, mesh.n_vertices, digest.hexdigest())
    if key not in _SAMPLES:
        if len(_SAMPLES) >= 4:
            _SAMPLES.pop(next(iter(_SAMPLES)))
        _SAMPLES[key] = _rasterise_layout(mesh, size)
    return _SAMPLES[key]


def _rasterise_layout(mesh: Mesh, size: int) -> TexelSamples:
    uv = mesh.uv
    screen = np.column_stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5, np.zeros(len(uv))])
    frags = rasterize(screen, mesh.triangles, size, size)
    covered = frags.triangle >= 0
    rows, cols = np.nonzero(covered)
    triangle = frags.triangle[rows, cols]
    bary = frags.barycentric[rows, cols].astype(np.float64)
    k = len(rows)
    weights = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(k), 3), mesh.triangles[triangle].ravel())),
                            shape=(k, mesh.n_vertices))
    return TexelSamples(rows, cols, triangle, bary, covered, weights)


def pad_gutter(images: list[np.ndarray], covered: np.ndarray, gutter: int) -> list[np.ndarray]:
    """``images`` with the texels outside the layout within ``gutter`` texels of it set to their
    nearest covered texel (a bake's gutter: bilinear lookups and mipmaps at the islands' borders
    then read the island's values, not the background)."""
    if gutter <= 0 or covered.all() or not covered.any():
        return images
    source = np.where(covered, 0, 1).astype(np.uint8)
    distance, label = cv2.distanceTransformWithLabels(source, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    near = (distance > 0) & (distance <= gutter)
    nearest = np.flatnonzero(covered.ravel())[label[near] - 1]  # labels number the covered texels in scan order
    out = []
    for image in images:
        flat = image.reshape(covered.size, -1).copy()
        flat[np.flatnonzero(near.ravel())] = flat[nearest]
        out.append(flat.reshape(image.shape))
    return out


class MeshFill:
    """Colours of the texels the camera did not see, filled *on the surface* (seamless across UV
    seams, unlike a blur of the atlas, whose neighbouring texels can lie on different parts of the
    head): per-vertex colours from the known texels, a harmonic extension over the seam-welded
    skin ``min sum_edges |c_i - c_j|^2 + sum_known a_i |c_i - k_i|^2 + eps |c - fill|^2`` (``eps`` = 0.2:
    the known colours reach about 1 / sqrt(eps) = 2 edges, 1-2 cm, then fade into the
    skin colour, so a background or hair colour at the photo's edge does not cover the head), and
    its interpolation back to the texels. Known texels within ``feather`` texels of an unknown one
    blend into the fill linearly with the distance, so the photo's edge (the hairline, the jaw,
    the side of the face) shows no step of colour or shading."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, samples: TexelSamples, eps: float = 0.2):
        _, weld = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
        self.weld = weld.ravel()
        n = int(self.weld.max()) + 1
        to_welded = sp.csr_matrix((np.ones(len(self.weld)), (np.arange(len(self.weld)), self.weld)), shape=(len(self.weld), n))
        self.weights = (samples.weights @ to_welded).tocsr()  # (k, n_welded)
        t = self.weld[triangles]
        rows = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
        cols = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
        adjacency = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
        adjacency = ((adjacency + adjacency.T) > 0).astype(np.float64)
        self.laplacian = sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency
        self.support = np.asarray(self.weights.sum(axis=0)).ravel()
        self.eps = eps
        self.samples = samples
        self._system = None

    def fill(self, layers: list[tuple[np.ndarray, np.ndarray]], fill: np.ndarray, feather: float,
             cap: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """(S, S, 3) float32 map from ``layers``: ``(values (m, 3), where (k,) bool)`` in priority
        order (the photo, then the mirror), each feathered into the ones below it, over the
        surface fill of everything they leave unknown, which tends to ``fill`` (3,). ``cap``
        (``(n,)`` weights per vertex of the mesh, ``(3,)`` colour): a hair cap painted over the
        fill in proportion to the weights (under the layers: the photo's skin stays where seen)."""
        k = len(self.samples.rows)
        known = np.zeros((k, 3))
        have = np.zeros(k, bool)
        for values, where in layers:
            new = where & ~have
            known[new] = values[new[where]]
            have |= new
        w = self.weights.T
        seen = np.asarray(w @ have.astype(np.float64)).ravel()
        fraction = seen / np.maximum(self.support, 1e-12)
        mean = (w @ (known * have[:, None])) / np.maximum(seen, 1e-12)[:, None]
        anchor = np.where(fraction > 0.3, 100.0 * fraction, 0.0)
        fill = np.asarray(fill, np.float64)
        key = hashlib.sha1(anchor.tobytes()).hexdigest()
        if self._system is None or self._system[0] != key:  # the photo and the albedo share it
            self._system = (key, splu((self.laplacian + sp.diags(anchor + self.eps)).tocsc()))
        system = self._system[1]
        vertex = np.stack([system.solve(anchor * mean[:, c] + self.eps * fill[c]) for c in range(3)], axis=1)
        colour = self.weights @ vertex
        if cap is not None:
            weight = self.samples.interpolate(np.asarray(cap[0], np.float64)[:, None])
            colour = (1 - weight) * colour + weight * cap[1]
        for values, where in reversed(layers):
            full = np.zeros((k, 3))
            full[where] = values
            keep = where * self._inside(where, feather)
            colour = keep[:, None] * full + (1 - keep[:, None]) * colour
        size = self.samples.covered.shape[0]
        out = np.empty((size, size, 3), np.float32)
        out[...] = fill
        out[self.samples.rows, self.samples.cols] = colour
        return pad_gutter([out], self.samples.covered, max(size // 128, 1))[0]

    def _inside(self, where: np.ndarray, feather: float) -> np.ndarray:
        """(k,) in [0, 1]: how far each sample is inside ``where``, ramping up over ``feather``
        texels from the nearest covered texel outside it."""
        if feather <= 0 or where.all():
            return np.ones(len(where))
        size = self.samples.covered.shape[0]
        outside = np.ones((size, size), np.uint8)
        outside[self.samples.rows[~where], self.samples.cols[~where]] = 0
        distance = cv2.distanceTransform(outside, cv2.DIST_L2, 5)
        return np.clip(distance[self.samples.rows, self.samples.cols] / max(feather, 1.0), 0, 1)
