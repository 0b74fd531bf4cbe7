"""Image space -> export space: metres, Y up, the face looking toward +Z.

Inside the library everything lives in image space (pixels, y down, z away from the camera; see
:mod:`lifelike.types`). Files are written in metres with Y up::

    X = s (x - ox),   Y = -s (y - oy),   Z = -s (z - oz)

a rotation by 180 degrees about X (so the handedness and the triangles' winding are kept) and a
uniform scale ``s`` chosen so that the distance between the two eye centres is ``interocular_mm``
(63 mm, the adult mean). The origin ``o`` is the centre of the landmarks' bounding box, so the head
sits at the origin of every viewer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lifelike.types import Landmarks

__all__ = ["ExportTransform", "export_transform", "eye_centres", "AXES_ONLY"]

# MediaPipe face mesh: iris centres (refined landmarks) and eye corners (outer, inner).
_IRIS_478 = (468, 473)
_CORNERS_468 = ((33, 133), (362, 263))
# iBUG-68 (0-based): eye corners of the two eyes.
_CORNERS_68 = ((36, 39), (42, 45))
_FLIP = np.array([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class ExportTransform:
    """A similarity from image space to export space (metres, Y up, face toward +Z).

    Attributes
    ----------
    scale : float
        Metres per image-space unit (pixel), ``s``.
    origin : (3,) float64
        Image-space point that maps to the export origin, ``o``.
    """

    scale: float
    origin: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map image-space points ``(..., 3)`` to export-space metres ``(..., 3) float64``."""
        p = np.asarray(points, dtype=np.float64)
        return (p - self.origin) * (self.scale * _FLIP)

    def apply_offsets(self, offsets: np.ndarray) -> np.ndarray:
        """Map displacements (morph-target deltas) ``(..., 3)``: rotated and scaled, not shifted."""
        return np.asarray(offsets, dtype=np.float64) * (self.scale * _FLIP)

    def apply_vectors(self, vectors: np.ndarray) -> np.ndarray:
        """Map directions (normals, tangents) ``(..., 3)``: rotated only, lengths kept."""
        return np.asarray(vectors, dtype=np.float64) * _FLIP

    def apply_lengths(self, lengths: np.ndarray) -> np.ndarray:
        """Map lengths (strand widths) from pixels to metres."""
        return np.asarray(lengths, dtype=np.float64) * self.scale

    def invert(self, points: np.ndarray) -> np.ndarray:
        """Map export-space points back to image space (the inverse of :meth:`apply`)."""
        return np.asarray(points, dtype=np.float64) / (self.scale * _FLIP) + self.origin

    @property
    def matrix(self) -> np.ndarray:
        """The ``(4, 4)`` homogeneous matrix of :meth:`apply` (column vectors)."""
        m = np.diag(np.append(self.scale * _FLIP, 1.0))
        m[:3, 3] = -self.scale * _FLIP * self.origin
        return m


#: The axis change alone (scale 1, origin 0): image-space pixels as Y-up, +Z-facing pixels.
AXES_ONLY = ExportTransform(scale=1.0, origin=np.zeros(3))


def eye_centres(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two eye centres ``(3,), (3,)`` of a landmark set.

    478 points (MediaPipe with iris): the iris centres 468 and 473. 468 points (MediaPipe without
    iris): the mean of each eye's corners 33/133 and 362/263. 68 points (iBUG): the mean of the
    corners 36/39 and 42/45.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"landmarks must be (n, 3) points, got shape {p.shape}")
    n = p.shape[0]
    if n >= 478:
        return p[_IRIS_478[0]], p[_IRIS_478[1]]
    if n == 468:
        corners = _CORNERS_468
    elif n == 68:
        corners = _CORNERS_68
    else:
        raise ValueError(f"expected 478, 468 or 68 landmarks to find the eyes, got {n}")
    return p[list(corners[0])].mean(axis=0), p[list(corners[1])].mean(axis=0)


def export_transform(landmarks_or_points: Landmarks | np.ndarray, interocular_mm: float = 63.0) -> ExportTransform:
    """The export transform that makes the interocular distance ``interocular_mm``.

    Parameters
    ----------
    landmarks_or_points : Landmarks or (n, 3) float
        Face landmarks in image space (478 MediaPipe points, 468 or iBUG 68; see :func:`eye_centres`).
    interocular_mm : float
        Distance between the eye centres in the exported file, millimetres.

    Returns
    -------
    ExportTransform
        ``scale = interocular_mm / 1000 / |e_left - e_right|`` (3D distance), origin at the centre
        of the landmarks' bounding box.

    Raises
    ------
    ValueError
        Too few landmarks, non-finite landmarks, coincident eyes or a non-positive distance.
    """
    points = landmarks_or_points.points if isinstance(landmarks_or_points, Landmarks) else landmarks_or_points
    p = np.asarray(points, dtype=np.float64)
    if not np.all(np.isfinite(p)):
        raise ValueError("landmarks contain NaN or infinite values")
    if not interocular_mm > 0:
        raise ValueError(f"interocular_mm must be positive, got {interocular_mm}")
    left, right = eye_centres(p)
    if p.shape[1] == 2:
        p = np.column_stack([p, np.zeros(len(p))])
        left, right = np.append(left, 0.0), np.append(right, 0.0)
    distance = float(np.linalg.norm(left - right))
    if distance <= 1e-9:
        raise ValueError("the two eye centres coincide; cannot scale the export")
    origin = 0.5 * (p.min(axis=0) + p.max(axis=0))
    return ExportTransform(scale=interocular_mm / 1000.0 / distance, origin=origin)
