"""Cameras that map 3D points to screen space ``(x_px, y_px, depth)`` for :func:`rasterize`.

Screen space follows the image-space convention of :mod:`lifelike.types`: ``x`` = column,
``y`` = row, pixel centres at integers, depth grows away from the camera (smaller is nearer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OrthographicCamera", "PinholeCamera", "frame_points"]


def _points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (n, 3), got shape {points.shape}")
    return points


@dataclass(frozen=True)
class OrthographicCamera:
    """The photo's orthographic camera: image-space points are already screen points.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    """

    width: int
    height: int

    #: Screen depth is linear in the surface, so plain screen-space barycentrics are exact.
    perspective = False

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project image-space points.

        Parameters
        ----------
        points : (n, 3) float
            Image-space ``(x, y, z)``.

        Returns
        -------
        (n, 3) float64
            ``(x_px, y_px, depth)``, here a copy of ``points``.
        """
        return _points(points).copy()


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera in the OpenCV frame (x right, y down, z forward, any length unit).

    ``x = f X / Z + cx``, ``y = f Y / Z + cy``, ``depth = Z``.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    focal : float
        Focal length in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integers).
    """

    width: int
    height: int
    focal: float
    cx: float
    cy: float

    #: Screen-space barycentrics must be perspective-corrected (see :func:`rasterize`).
    perspective = True

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float) -> "PinholeCamera":
        """A centred camera whose horizontal field of view is ``fov_deg`` degrees."""
        focal = 0.5 * width / np.tan(np.radians(fov_deg) / 2.0)
        return cls(width, height, float(focal), (width - 1) / 2.0, (height - 1) / 2.0)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project camera-frame points.

        Parameters
        ----------
        points : (n, 3) float
            Camera-frame ``(X, Y, Z)``; points with ``Z <= 0`` (behind the camera) get NaN
            screen coordinates, and :func:`rasterize` drops their triangles.

        Returns
        -------
        (n, 3) float64
            ``(x_px, y_px, Z)``.
        """
        points = _points(points)
        z = points[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 0, 1.0 / z, np.nan)
        out = np.empty_like(points)
        out[:, 0] = self.focal * points[:, 0] * inv + self.cx
        out[:, 1] = self.focal * points[:, 1] * inv + self.cy
        out[:, 2] = z
        return out

    def unproject(self, x: np.ndarray, y: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Camera-frame points ``(..., 3)`` of pixels ``(x, y)`` at depth ``Z``."""
        depth = np.asarray(depth, dtype=np.float64)
        X = (np.asarray(x, dtype=np.float64) - self.cx) * depth / self.focal
        Y = (np.asarray(y, dtype=np.float64) - self.cy) * depth / self.focal
        return np.stack([X, Y, depth], axis=-1)


def frame_points(points_yup: np.ndarray, width: int, height: int, *, fill: float = 0.8) -> np.ndarray:
    """Place a Y-up model (metres or any unit, facing +Z) in image space for the orthographic camera.

    The inverse of the export transform of :mod:`lifelike.types` (``x = X / s``, ``y = -Y / s``,
    ``z = -Z / s``), with ``s`` and an offset chosen so the model's x-y bounding box fills
    ``fill`` of the image and is centred; depths start at 0 for the nearest point.

    Parameters
    ----------
    points_yup : (n, 3) float
    width, height : int
    fill : float
        Fraction of the limiting image side the model spans.

    Returns
    -------
    (n, 3) float64
        Image-space points (pixels).
    """
    p = _points(points_yup) * np.array([1.0, -1.0, -1.0])
    lo, hi = p.min(axis=0), p.max(axis=0)
    scale = fill * min(width / max(hi[0] - lo[0], 1e-12), height / max(hi[1] - lo[1], 1e-12))
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    out = p * scale
    out[:, :2] += centre - scale * (lo[:2] + hi[:2]) / 2.0
    out[:, 2] -= out[:, 2].min()
    return out
