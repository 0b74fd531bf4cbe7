"""Refine anyone's coarse mesh with the photo's wrinkles (thesis 1.2.4 and 2.3).

"Any method that preserves a direct vertex-pixel relation is usable": the user's mesh, already
aligned with the photo (vertices in image space: x = column, y = row, z = depth in pixels, see
:mod:`lifelike.types`), is rasterised into a :class:`PixelSurface`, the detail stage runs on it, and
the displacement is written back onto the user's own vertices (bilinear at each vertex's pixel;
vertices hidden behind the surface, or off the face, keep their place). Topology is untouched.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
from scipy.ndimage import map_coordinates

from lifelike.detail.recover import DetailOptions, DetailResult, recover_detail
from lifelike.errors import MeshInputError
from lifelike.face.coarse import surface_from_mesh
from lifelike.lighting import fit_lighting
from lifelike.render.raster import vertex_normals
from lifelike.types import FaceMasks, Lighting, Mesh

__all__ = ["refine_mesh", "vertex_displacement"]

logger = logging.getLogger(__name__)


def vertex_displacement(mesh: Mesh, result: DetailResult, surface_depth: np.ndarray, *,
                        visibility_tolerance: float = 2.0) -> np.ndarray:
    """The displacement ``dz`` (n,) at each vertex's pixel, 0 for vertices the camera does not see.

    A vertex is visible when its depth is within ``visibility_tolerance`` pixels of the rasterised
    surface's depth at its pixel (the nearest surface is what the photo shows).
    """
    v = mesh.vertices
    coords = np.vstack([v[:, 1], v[:, 0]])  # (row, col); pixel centres are integers
    dz = map_coordinates(result.displacement, coords, order=1, mode="constant", cval=0.0)
    depth = map_coordinates(np.nan_to_num(surface_depth, nan=np.inf), coords, order=0, mode="constant", cval=np.inf)
    visible = np.isfinite(depth) & (np.abs(v[:, 2] - depth) <= visibility_tolerance)
    return np.where(visible, dz, 0.0)


def refine_mesh(photo_pixels: np.ndarray, mesh: Mesh, *, lighting: Lighting | None = None,
                masks: FaceMasks | None = None, hair_mask: np.ndarray | None = None, method: str = "residual",
                options: DetailOptions = DetailOptions(),
                glasses_mask: np.ndarray | None = None) -> tuple[Mesh, DetailResult]:
    """Add the photo's wrinkles to a user's image-space mesh.

    Parameters
    ----------
    photo_pixels : (h, w, 3) float
        The photo the mesh is aligned with, values in [0, 1].
    mesh : Mesh
        Image-space vertices (pixels, z away from the camera), any topology.
    lighting : Lighting, optional
        Default: fitted to the photo with the rasterised mesh's normals
        (:func:`lifelike.lighting.fit_lighting`).
    masks : FaceMasks, optional
        Default: the whole rasterised mesh is "face" (no eyes/mouth/brows known): pass the
        landmark masks (``face_masks(detect_landmarks(photo), shape)``) for a face photo.
    hair_mask, method, options, glasses_mask
        As :func:`lifelike.detail.recover_detail`.

    Returns
    -------
    Mesh
        Same triangles and UVs, displaced vertices, recomputed normals.
    DetailResult
        The stage's result on the rasterised surface (its maps are in image space).
    """
    v = np.asarray(mesh.vertices, float)
    if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
        raise MeshInputError("the mesh's vertices must be finite (n, 3) image-space coordinates; check its camera alignment")
    shape = photo_pixels.shape[:2]
    surface = surface_from_mesh(mesh, shape, region=None if masks is None else masks.face)
    if not surface.mask.any():
        raise MeshInputError("the mesh does not cover the photo: give vertices in the photo's pixel coordinates")
    if masks is None:
        empty = np.zeros(shape, bool)
        masks = FaceMasks(face=surface.mask, eyes=empty, mouth=empty, brows=empty, lips=empty)
    if lighting is None:
        lighting = fit_lighting(photo_pixels, surface.normals, surface.mask)
    result = recover_detail(photo_pixels, surface, lighting, masks, hair_mask=hair_mask, method=method, options=options,
                            glasses_mask=glasses_mask)
    dz = vertex_displacement(mesh, result, surface.depth)
    moved = v.copy()
    moved[:, 2] += dz
    logger.info("refine: %d of %d vertices moved, max %.3g px", int(np.count_nonzero(dz)), len(v), float(np.abs(dz).max()))
    return replace(mesh, vertices=moved, normals=vertex_normals(moved, mesh.triangles)), result
