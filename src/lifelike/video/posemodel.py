"""The detector's non-rigid response to head pose over the whole range a performer turns (thesis 4.7).

MediaPipe's 478 landmarks do not rotate rigidly with the head: the rig's *neutral* face turned 50
degrees reads, after the best similarity alignment, as frowns and a pushed jaw. The rig's rest face
is rendered on a regular grid of yaw x pitch (:func:`wide_grid`, roll 0) and what the detector
reports beyond a rigid motion is kept (:attr:`RigLandmarks.wide_residuals`). A performer's frame is
placed on that grid by its head rotation with the roll about the camera axis removed
(:func:`head_yaw_pitch`: the detector crops the face rotated upright, so an in-plane roll changes
nothing after the alignment), the residual there is interpolated linearly (:func:`pose_offsets`)
and subtracted, and what the interpolation cannot know, the spread of the nearby grid residuals
about it, whitens the solve (:func:`pose_noise_samples`).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
from scipy.spatial.transform import Rotation

__all__ = ["wide_grid", "head_yaw_pitch", "pose_offsets", "pose_noise_samples"]


def wide_grid(step: float, extent=(65.0, 35.0)) -> np.ndarray:
    """``(n, 3)`` head rotations (yaw, pitch, roll = 0 in degrees, Y-up ``"yxz"`` Euler angles) on a
    regular grid of about ``step`` degrees over ``+-extent`` (both ends included, the frontal pose
    when the count is odd). The default extent reaches one 5-degree step past the +-60 / +-30 a
    performer is expected to turn, so those poses are interpolated, not extrapolated."""
    if step <= 0:
        return np.zeros((0, 3))
    axes = [np.linspace(-e, e, int(round(2 * e / step)) + 1) for e in extent]
    yaw, pitch = np.meshgrid(*axes, indexing="ij")
    return np.stack([yaw.ravel(), pitch.ravel(), np.zeros(yaw.size)], axis=1)


def head_yaw_pitch(rotations: np.ndarray, frontal: np.ndarray) -> np.ndarray:
    """``(f, 2)`` degrees: the head rotation relative to the frontal rendering, ``Q = R F^T =
    R_z(roll) R_y(yaw) R_x(pitch)`` in image space (z the viewing axis), without its roll.

    Parameters
    ----------
    rotations : (f, 3, 3) float
        Rotation from the rig's rest landmarks (rig space) to each frame's landmarks.
    frontal : (3, 3) float
        The same rotation for the frontal rendering (rig space -> screen).
    """
    q = np.einsum("fij,kj->fik", np.asarray(rotations, np.float64), np.asarray(frontal, np.float64))
    return Rotation.from_matrix(q).as_euler("ZYX", degrees=True)[:, 1:]


def pose_offsets(rotations: np.ndarray, rig_lm, frontal: np.ndarray) -> np.ndarray:
    """``(f, 478, 3)`` what the detector reports, beyond a rigid motion, for the rig's *neutral*
    face at each frame's head pose: :attr:`RigLandmarks.wide_residuals` interpolated linearly
    (barycentric on the Delaunay triangles of the grid's yaw-pitch points, the nearest grid
    residual outside them) at :func:`head_yaw_pitch`.

    Parameters
    ----------
    rotations : (f, 3, 3) float
        Rotation from the rig's rest landmarks (rig space) to each frame's landmarks.
    rig_lm : RigLandmarks
        With ``wide_residuals`` and ``wide_rotations``.
    frontal : (3, 3) float
        The same rotation for the frontal rendering (rig space -> screen).
    """
    grid = head_yaw_pitch(rig_lm.wide_rotations, frontal)
    values = rig_lm.wide_residuals.reshape(len(grid), -1)
    at = head_yaw_pitch(rotations, frontal)
    out = LinearNDInterpolator(grid, values)(at) if len(grid) >= 3 else np.full((len(at), values.shape[1]), np.nan)
    outside = ~np.isfinite(out).all(axis=1)
    if outside.any():
        out[outside] = NearestNDInterpolator(grid, values)(at[outside])
    return out.reshape((len(at),) + rig_lm.wide_residuals.shape[1:])


def pose_noise_samples(rotations: np.ndarray, rig_lm, frontal: np.ndarray, offsets: np.ndarray,
                       sigma: float = 15.0, count: int = 16) -> np.ndarray:
    """``(f, n + count, 478, 3)`` per-frame samples of the detector's pose noise for the whitening:
    the near-frontal :attr:`RigLandmarks.pose_residuals` for every frame, plus the ``count`` grid
    residuals nearest the frame's pose (in yaw-pitch degrees) *minus* the interpolated ``offsets``
    of that frame, scaled by ``exp(-(distance / sigma)^2 / 4)`` (the square root of a Gaussian
    weight): how far the detector's response may stray from the interpolated one near this pose."""
    grid = head_yaw_pitch(rig_lm.wide_rotations, frontal)
    at = head_yaw_pitch(rotations, frontal)
    distance = np.linalg.norm(at[:, None] - grid[None], axis=2)
    count = min(count, len(grid))
    near = np.argsort(distance, axis=1)[:, :count]
    weight = np.exp(-0.25 * (np.take_along_axis(distance, near, axis=1) / sigma) ** 2)
    local = weight[:, :, None, None] * (rig_lm.wide_residuals[near] - offsets[:, None])
    base = np.broadcast_to(rig_lm.pose_residuals, (rotations.shape[0],) + rig_lm.pose_residuals.shape)
    return np.concatenate([base, local], axis=1)
