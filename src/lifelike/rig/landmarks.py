"""Automatic landmarks on a template or target mesh (any rig works without markers).

The mesh is rendered frontally (Y up, face toward +Z) with the project's rasteriser and shaded grey
with a soft key light, the same MediaPipe detector as for photos finds the face, and each iBUG-68
point (:data:`lifelike.face.landmarks.IBUG68`) is lifted back onto the surface through the z-buffer:
the visible triangle under the point and its barycentrics give a 3D point on the mesh.
"""

from __future__ import annotations

import logging

import numpy as np

from lifelike.errors import NoFaceError, TemplateError
from lifelike.face.landmarks import IBUG68, detect_landmarks
from lifelike.render.camera import frame_points
from lifelike.render.raster import interpolate, rasterize, vertex_normals
from lifelike.render.sh import directional_light, shading
from lifelike.types import Mesh, Photo

__all__ = ["template_landmarks", "render_grey", "lift_points"]

logger = logging.getLogger(__name__)


def render_grey(vertices_yup: np.ndarray, triangles: np.ndarray, size: int = 1024, *, fill: float = 0.85):
    """Frontal grey rendering of a Y-up mesh facing +Z.

    Returns
    -------
    image : (size, size, 3) float32 in [0, 1]
    screen : (n, 3) float64
        Image-space positions of the vertices (pixels).
    fragments : lifelike.render.raster.Fragments
    """
    screen = frame_points(vertices_yup, size, size, fill=fill)
    frags = rasterize(screen, triangles, size, size)
    normals = vertex_normals(screen, triangles)
    n_img = interpolate(frags, normals)
    n_img /= np.maximum(np.linalg.norm(n_img, axis=2, keepdims=True), 1e-12)
    light = directional_light((0.3, -0.4, -1.0), ambient=0.25)
    grey = np.clip(shading(n_img, light), 0.0, None)
    grey = 0.85 * grey / max(float(np.percentile(grey[frags.mask], 99)), 1e-6)
    image = np.clip(grey, 0, 1) * np.array([0.86, 0.72, 0.64])  # a skin tint helps the detector
    image[~frags.mask] = 0.1
    return image.astype(np.float32), screen, frags


def lift_points(points2d: np.ndarray, vertices: np.ndarray, fragments, *,
                rim_reach: float | None = 0.02) -> np.ndarray:
    """3D surface points under image points: the visible triangle's barycentric interpolation.

    Points over an empty pixel (just off the silhouette) use the nearest covered pixel. Points over
    a hole that shows the far side of the head (an eye socket's back wall through the lids, the
    mouth's inside) keep their place across the face but take the depth of the nearest pixel of the
    near surface within ``rim_reach`` of the image size: the lid rim a viewer takes the landmark to
    be on (``vertices`` are frontal: depth is their third coordinate, as :func:`render_grey` draws).
    ``rim_reach=None`` lifts every point onto whatever the pixel shows. (MakeHuman's lid landmarks
    were lifted 30 mm deep into the socket, and the mapping then matched the lids of every photo to
    the socket lining, whose blink moves up: the lids crumpled instead of closing.)

    Parameters
    ----------
    points2d : (k, 2) float, pixel ``(x, y)``
    vertices : (n, 3) float, in whatever space the result should be in
    fragments : Fragments of the same vertex order

    Returns
    -------
    (k, 3) float64
    """
    mask = fragments.mask
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    out = np.empty((len(points2d), 3))
    v = np.asarray(vertices, np.float64)
    reach = None if rim_reach is None else max(2, int(round(rim_reach * max(h, w))))
    for k, (x, y) in enumerate(np.asarray(points2d, np.float64)):
        c, r = int(round(np.clip(x, 0, w - 1))), int(round(np.clip(y, 0, h - 1)))
        if not mask[r, c]:
            j = int(np.argmin((xs - x) ** 2 + (ys - y) ** 2))
            r, c = ys[j], xs[j]
        out[k] = _lift(fragments, v, r, c)
        rim = (r, c) if reach is None else _near_rim(fragments.depth, r, c, reach)
        if rim != (r, c):
            # Keep where the detector put it across the face; take the depth of the rim.
            out[k, 2] = _lift(fragments, v, *rim)[2]
    return out


def _lift(fragments, vertices: np.ndarray, r: int, c: int) -> np.ndarray:
    tri = fragments.triangles[fragments.triangle[r, c]]
    return fragments.barycentric[r, c] @ vertices[tri]


def _near_rim(depth: np.ndarray, r: int, c: int, reach: int) -> tuple[int, int]:
    """``(r, c)``, or the nearest pixel within ``reach`` at the surrounding surface's depth when
    ``(r, c)`` lies more than ``reach`` pixels behind it: behind most of its neighbourhood (the
    median), which a hole is and the side of a nose is not."""
    h, w = depth.shape
    r0, r1, c0, c1 = max(0, r - reach), min(h, r + reach + 1), max(0, c - reach), min(w, c + reach + 1)
    window = depth[r0:r1, c0:c1]  # smaller = nearer the camera; +inf where empty
    covered = np.isfinite(window)
    if not covered.any():
        return r, c
    around = float(np.median(window[covered]))
    if depth[r, c] - around <= reach:
        return r, c
    rows, cols = np.nonzero(window <= around + reach)
    j = int(np.argmin((rows + r0 - r) ** 2 + (cols + c0 - c) ** 2))
    return int(rows[j] + r0), int(cols[j] + c0)


def template_landmarks(mesh_yup: Mesh, *, size: int = 768, fills=(0.7, 0.85, 1.0),
                       rim_reach: float | None = 0.02) -> np.ndarray:
    """iBUG-68 landmarks ``(68, 3)`` on a Y-up, +Z-facing mesh, in the mesh's own coordinates.

    The detector runs on renderings at several zooms (``fills``); the lifted 3D points are
    averaged per landmark (the median), which halves the detector's jitter.

    Raises
    ------
    TemplateError
        The detector finds no face on any rendering (the mesh is not a frontal face).
    """
    found = []
    for fill in fills:
        image, _, frags = render_grey(mesh_yup.vertices, mesh_yup.triangles, size, fill=fill)
        try:
            lm = detect_landmarks(Photo(pixels=image, path="template rendering"))
        except NoFaceError:
            continue
        found.append(lift_points(lm.points[IBUG68, :2], mesh_yup.vertices, frags, rim_reach=rim_reach))
    if not found:
        raise TemplateError(
            "no face found on a frontal rendering of the mesh; give a mesh that faces +Z with Y up "
            "(or the camera, in image space), or pass its 68 landmarks"
        )
    logger.debug("mesh landmarks from %d of %d renderings", len(found), len(fills))
    return np.median(np.stack(found), axis=0)
