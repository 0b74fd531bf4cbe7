"""The detector's non-rigid response to head pose over the whole range a performer turns (thesis 4.7).

MediaPipe's 478 landmarks do not rotate rigidly with the head: the rig's *neutral* face turned 50
degrees reads, after the best similarity alignment, as frowns and a pushed jaw. The rig's rest face
is rendered on a regular grid of yaw x pitch (:func:`wide_grid`, roll 0) and what the detector
reports beyond a rigid motion is kept (:attr:`RigLandmarks.wide_residuals`). A performer's frame is
placed on that grid by its head rotation with the roll about the camera axis removed
(:func:`head_yaw_pitch`: the detector crops the face rotated upright, so an in-plane roll changes
nothing after the alignment), the residual there is interpolated linearly (:func:`pose_offsets`)
and subtracted, and what the interpolation cannot know, the spread of the nearby grid residuals
about it, whitens the solve (:func:`pose_noise_samples`). The detector's response to some
blendshapes (blinks) changes with the pose as well; where those were measured on a grid of poses,
the basis is interpolated per frame the same way (:func:`posed_basis`).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
from scipy.spatial.transform import Rotation

__all__ = ["wide_grid", "head_yaw_pitch", "pose_offsets", "pose_noise_samples", "posed_basis", "grid_interpolated"]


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
    return _interpolated(head_yaw_pitch(rig_lm.wide_rotations, frontal), rig_lm.wide_residuals,
                         head_yaw_pitch(rotations, frontal))


def _interpolated(grid: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values (n, ...)`` given at the yaw-pitch points ``grid (n, 2)``, interpolated linearly at
    ``at (f, 2)`` (barycentric on the Delaunay triangles, the nearest value outside them)."""
    flat = values.reshape(len(grid), -1)
    out = LinearNDInterpolator(grid, flat)(at) if len(grid) >= 3 else np.full((len(at), flat.shape[1]), np.nan)
    outside = ~np.isfinite(out).all(axis=1)
    if outside.any():
        out[outside] = NearestNDInterpolator(grid, flat)(at[outside])
    return out.reshape((len(at),) + values.shape[1:])


def _corners(grid: np.ndarray, at: np.ndarray):
    """The bilinear interpolation on the regular yaw-pitch grid whose nodes are ``grid (n, 2)``
    (some may be missing: a missing node stands for its nearest measured one), clamped to its
    extent: ``index (f, 4)`` of the nodes and ``weight (f, 4)`` for each point of ``at (f, 2)``."""
    axes = [np.unique(grid[:, j]) for j in range(2)]
    cell = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    nearest = np.argmin(((cell[:, None] - grid[None]) ** 2).sum(axis=2), axis=1).reshape(axes[0].size, axes[1].size)
    at = np.asarray(at, np.float64)
    pos, frac = [], []
    for j, a in enumerate(axes):
        x = np.clip(at[:, j], a[0], a[-1])
        i = np.clip(np.searchsorted(a, x, side="right") - 1, 0, max(a.size - 2, 0))
        span = np.maximum(a[np.minimum(i + 1, a.size - 1)] - a[i], 1e-300)
        pos.append(i)
        frac.append(np.clip((x - a[i]) / span, 0.0, 1.0) if a.size > 1 else np.zeros_like(x))
    (i0, j0), (u, v) = pos, frac
    i1, j1 = np.minimum(i0 + 1, axes[0].size - 1), np.minimum(j0 + 1, axes[1].size - 1)
    index = np.stack([nearest[i0, j0], nearest[i1, j0], nearest[i0, j1], nearest[i1, j1]], axis=1)
    weight = np.stack([(1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v], axis=1)
    return index, weight


def grid_interpolated(grid: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values (n, ...)`` given at the nodes ``grid (n, 2)`` of a regular grid of *nominal* poses
    (:attr:`RigLandmarks.wide_poses`, some nodes missing), interpolated bilinearly at ``at (f, 2)``
    (:func:`_corners`)."""
    index, weight = _corners(np.asarray(grid, np.float64), at)
    return np.einsum("fk,fk...->f...", weight, np.asarray(values, np.float64)[index])


def posed_basis(rotations: np.ndarray, rig_lm, frontal: np.ndarray) -> np.ndarray:
    """``(f, K, 478, 3)`` the rig's landmark basis at each frame's head pose: :attr:`RigLandmarks.deltas`
    with the channels of :attr:`RigLandmarks.posed_names` replaced by their response measured on
    the pose grid (:attr:`RigLandmarks.posed_deltas`), interpolated like :func:`pose_offsets` and
    scaled by the ratio of the frontal basis's norm to the response at the grid's most frontal
    pose, so that the two meet there (they are measured on different renderings).
    """
    grid = head_yaw_pitch(rig_lm.posed_rotations, frontal)
    at = head_yaw_pitch(rotations, frontal)
    index = [rig_lm.names.index(n) for n in rig_lm.posed_names]
    centre = int(np.argmin(np.linalg.norm(grid, axis=1)))
    ratio = (np.linalg.norm(rig_lm.deltas[index].reshape(len(index), -1), axis=1)
             / np.maximum(np.linalg.norm(rig_lm.posed_deltas[centre].reshape(len(index), -1), axis=1), 1e-300))
    basis = np.repeat(np.asarray(rig_lm.deltas, np.float64)[None], len(at), axis=0)
    basis[:, index] = _interpolated(grid, rig_lm.posed_deltas, at) * ratio[:, None, None]
    return basis


def pose_noise_samples(rotations: np.ndarray, rig_lm, frontal: np.ndarray, offsets: np.ndarray,
                       sigma: float = 15.0, count: int = 16, jitter_count: int = 8) -> np.ndarray:
    """``(f, n + count + jitter_count, 478, 3)`` per-frame samples of the detector's pose noise for
    the whitening: the near-frontal :attr:`RigLandmarks.pose_residuals` for every frame, the
    ``count`` grid residuals nearest the frame's pose (in yaw-pitch degrees) *minus* the
    interpolated ``offsets`` of that frame, and the ``jitter_count`` nearest samples of what a
    tracked frame reports beyond the grid (:attr:`RigLandmarks.jitter_residuals`), each scaled by
    ``exp(-(distance / sigma)^2 / 4)`` (the square root of a Gaussian weight): how far the
    detector's response may stray from the interpolated one near this pose."""
    grid = head_yaw_pitch(rig_lm.wide_rotations, frontal)
    at = head_yaw_pitch(rotations, frontal)
    distance = np.linalg.norm(at[:, None] - grid[None], axis=2)
    count = min(count, len(grid))
    near = np.argsort(distance, axis=1)[:, :count]
    weight = np.exp(-0.25 * (np.take_along_axis(distance, near, axis=1) / sigma) ** 2)
    local = weight[:, :, None, None] * (rig_lm.wide_residuals[near] - offsets[:, None])
    base = np.broadcast_to(rig_lm.pose_residuals, (rotations.shape[0],) + rig_lm.pose_residuals.shape)
    jitter = getattr(rig_lm, "jitter_residuals", None)
    if jitter is None or not len(jitter) or getattr(rig_lm, "wide_poses", None) is None:
        return np.concatenate([base, local], axis=1)
    # the jitter samples' place in the same chart: where the grid's renderings were found, interpolated
    placed = grid_interpolated(rig_lm.wide_poses, grid, rig_lm.jitter_poses)
    distance = np.linalg.norm(at[:, None] - placed[None], axis=2)
    near = np.argsort(distance, axis=1)[:, : min(jitter_count, len(jitter))]
    weight = np.exp(-0.25 * (np.take_along_axis(distance, near, axis=1) / sigma) ** 2)
    return np.concatenate([base, local, weight[:, :, None, None] * jitter[near]], axis=1)
