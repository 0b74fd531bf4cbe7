"""Frontal grey rendering of a Y-up rig at a fixed framing (performer-like frames and the preview).

Same look as :func:`lifelike.rig.landmarks.render_grey` (grey Lambert key light, skin tint) but the
framing is fixed by a box the caller gives, so an animated rig does not re-centre frame by frame.
"""

from __future__ import annotations

import numpy as np

from lifelike.render.raster import interpolate, rasterize, vertex_normals
from lifelike.render.sh import directional_light, shading

__all__ = ["Framing", "framing", "render_frontal", "face_colours", "YUP_FLIP"]

#: Y up / facing +Z to image space (y down, z away from the camera), and back: the same flip.
YUP_FLIP = np.array([1.0, -1.0, -1.0])


class Framing:
    """Y-up model -> image pixels: ``screen = scale * (x, -y, -z) + offset``."""

    def __init__(self, scale: float, offset: np.ndarray, width: int, height: int):
        self.scale, self.offset, self.width, self.height = float(scale), np.asarray(offset, np.float64), width, height

    def to_screen(self, points_yup: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(points_yup, np.float64) * YUP_FLIP + self.offset

    def to_model(self, vectors_screen: np.ndarray) -> np.ndarray:
        """Screen *displacements* back to model units (no offset)."""
        return np.asarray(vectors_screen, np.float64) * YUP_FLIP / self.scale


def framing(points_yup: np.ndarray, width: int = 640, height: int = 480, *, fill: float = 0.8) -> Framing:
    """The framing where the x-y box of ``points_yup (k, 3)`` (e.g. the face landmarks) spans
    ``fill`` of the image height, centred."""
    p = np.asarray(points_yup, np.float64) * YUP_FLIP
    lo, hi = p.min(axis=0), p.max(axis=0)
    scale = fill * min(height / max(hi[1] - lo[1], 1e-12), width / max(hi[0] - lo[0], 1e-12))
    offset = np.array([(width - 1) / 2.0, (height - 1) / 2.0, 0.0]) - scale * np.append((lo[:2] + hi[:2]) / 2, 0.0)
    return Framing(scale, offset, width, height)


def face_colours(vertices_yup: np.ndarray, landmarks68_yup: np.ndarray) -> np.ndarray:
    """Per-vertex colours ``(n, 3)``: skin, with darker brows and eyes and red lips painted from the
    68 landmarks (in the frontal x-y plane, front half only). An untextured grey head gives the
    landmark detector nothing to lock brows and lips onto: they jitter by several pixels."""
    from matplotlib.path import Path as _Path  # noqa: PLC0415

    v = np.asarray(vertices_yup, np.float64)
    lm = np.asarray(landmarks68_yup, np.float64)
    colours = np.tile([0.86, 0.72, 0.64], (v.shape[0], 1))
    front = v[:, 2] > np.median(lm[:, 2]) - 0.5 * np.ptp(lm[:, 2])
    size = float(np.ptp(lm[:, 0]))

    def near_polyline(points, radius):
        a, b = points[:-1, :2], points[1:, :2]
        ab = b - a
        t = np.clip(np.einsum("nsk,sk->ns", v[:, None, :2] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-18), 0, 1)
        dist = np.linalg.norm(v[:, None, :2] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)
        return dist < radius

    for brow in (lm[17:22], lm[22:27]):
        colours[front & near_polyline(brow, 0.025 * size)] = (0.30, 0.22, 0.18)
    for eye in (lm[36:42], lm[42:48]):
        colours[front & _Path(eye[:, :2]).contains_points(v[:, :2])] = (0.25, 0.2, 0.2)
    lips = _Path(lm[48:60, :2]).contains_points(v[:, :2]) & ~_Path(lm[60:68, :2]).contains_points(v[:, :2])
    colours[front & lips] = (0.72, 0.38, 0.36)
    return colours


def render_frontal(vertices_yup: np.ndarray, triangles: np.ndarray, frame: Framing,
                   colours: np.ndarray | None = None) -> np.ndarray:
    """``(h, w, 3) uint8`` shaded rendering of the mesh in ``frame`` (per-vertex ``colours (n, 3)``
    in [0, 1], default a uniform skin tint)."""
    screen = frame.to_screen(vertices_yup)
    screen[:, 2] -= screen[:, 2].min()
    frags = rasterize(screen, triangles, frame.width, frame.height)
    n_img = interpolate(frags, vertex_normals(screen, triangles))
    n_img /= np.maximum(np.linalg.norm(n_img, axis=2, keepdims=True), 1e-12)
    grey = np.clip(shading(n_img, directional_light((0.3, -0.4, -1.0), ambient=0.25)), 0.0, 1.0)
    image = grey * (np.array([0.86, 0.72, 0.64]) if colours is None else interpolate(frags, colours))
    image[~frags.mask] = 0.1
    return (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)
