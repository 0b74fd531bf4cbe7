"""The pose grid: its layout, the yaw-pitch of a rotation without its roll, and the interpolation."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.video.posemodel import head_yaw_pitch, pose_noise_samples, pose_offsets, wide_grid
from lifelike.video.render import YUP_FLIP

FRONTAL = np.diag(YUP_FLIP)  # a Y-up rig seen by the image-space detector


def _image_rotations(yaw, pitch, roll=0.0):
    """Rig (Y up) -> image rotations: the head turned by Y-up ``"yxz"`` angles, as the calibration
    renders it, then rolled about the camera axis."""
    head = Rotation.from_euler("yxz", np.stack([yaw, pitch, np.zeros_like(yaw)], 1), degrees=True).as_matrix()
    camera_roll = Rotation.from_euler("z", np.broadcast_to(roll, np.shape(yaw))[:, None], degrees=True).as_matrix()
    return camera_roll @ FRONTAL @ head


def test_wide_grid_spans_the_extent_with_the_frontal_pose():
    grid = wide_grid(5.0, (65.0, 35.0))
    assert grid.shape == (27 * 15, 3)
    assert np.allclose(grid.min(axis=0), [-65, -35, 0]) and np.allclose(grid.max(axis=0), [65, 35, 0])
    assert np.any(np.all(grid == 0, axis=1))
    assert wide_grid(0.0).shape == (0, 3)


def test_yaw_pitch_is_the_same_under_a_camera_roll():
    yaw, pitch = np.array([-50.0, 0.0, 20.0, 60.0]), np.array([10.0, -30.0, 25.0, 0.0])
    plain = head_yaw_pitch(_image_rotations(yaw, pitch), FRONTAL)
    rolled = head_yaw_pitch(_image_rotations(yaw, pitch, 12.0), FRONTAL)
    np.testing.assert_allclose(rolled, plain, atol=1e-9)
    # a pure turn or nod reads as itself (signs follow the image axes); mixed ones are another chart
    pure = head_yaw_pitch(_image_rotations(np.array([0.0, 40.0, 0.0]), np.array([0.0, 0.0, -25.0])), FRONTAL)
    np.testing.assert_allclose(np.abs(pure), [[0, 0], [40, 0], [0, 25]], atol=1e-9)


def test_offsets_interpolate_a_linear_response_exactly_and_clamp_outside():
    grid = wide_grid(15.0, (60.0, 30.0))
    rotations = _image_rotations(grid[:, 0], grid[:, 1])
    yp = head_yaw_pitch(rotations, FRONTAL)
    field = np.random.default_rng(0).normal(size=(2, 478, 3))
    rl = SimpleNamespace(wide_rotations=rotations, wide_residuals=np.einsum("nc,cmi->nmi", yp, field),
                         pose_residuals=np.zeros((4, 478, 3)))
    at = _image_rotations(np.array([7.0, -41.0, 80.0]), np.array([-12.0, 22.0, 0.0]))
    got = pose_offsets(at, rl, FRONTAL)
    want = np.einsum("nc,cmi->nmi", head_yaw_pitch(at, FRONTAL), field)
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-6)
    edge = np.argmin(np.linalg.norm(yp - head_yaw_pitch(at[2:], FRONTAL), axis=1))
    np.testing.assert_allclose(got[2], rl.wide_residuals[edge], atol=1e-9)  # beyond the grid: the nearest
    noise = pose_noise_samples(at, rl, FRONTAL, got, count=6)
    assert noise.shape == (3, 4 + 6, 478, 3)
    # the grid samples are taken about the interpolated offset: near a grid point, small
    assert np.abs(noise[0, 4:]).max() < np.abs(rl.wide_residuals).max()


def test_posed_basis_interpolates_the_measured_response_and_keeps_the_other_channels():
    from lifelike.video.calibration import RigLandmarks
    from lifelike.video.posemodel import posed_basis

    rng = np.random.default_rng(1)
    grid = wide_grid(10.0, (60.0, 30.0))
    rotations = _image_rotations(grid[:, 0], grid[:, 1])
    yp = head_yaw_pitch(rotations, FRONTAL)
    deltas = rng.normal(size=(3, 478, 3))
    field = rng.normal(size=(2, 478, 3)) * 0.01
    # channel 1 responds differently with the pose: its frontal value plus a linear change
    response = (deltas[1] * 0.5)[None, None] + np.einsum("nc,cmi->nmi", yp, field)[:, None]
    rl = RigLandmarks(rest=np.zeros((478, 3)), deltas=deltas, names=("a", "b", "c"), posed_names=("b",),
                      posed_deltas=response, posed_rotations=rotations)
    at = _image_rotations(np.array([0.0, 23.0, -47.0]), np.array([0.0, -12.0, 26.0]))
    got = posed_basis(at, rl, FRONTAL)
    assert got.shape == (3, 3, 478, 3)
    np.testing.assert_array_equal(got[:, [0, 2]], np.broadcast_to(deltas[[0, 2]], (3, 2, 478, 3)))
    # scaled so the frontal pose gives the frontal basis (the slope), elsewhere the same scale
    want = 2.0 * (deltas[1] * 0.5 + np.einsum("fc,cmi->fmi", head_yaw_pitch(at, FRONTAL), field))
    np.testing.assert_allclose(got[:, 1], want, atol=1e-9)
    np.testing.assert_allclose(got[0, 1], deltas[1], atol=1e-9)
    # a rig of fewer shapes keeps only its own posed channels
    assert rl.select(("c", "a")).posed_deltas is None and rl.select(("c", "a")).posed_names == ()
    both = rl.select(("b", "a"))
    assert both.posed_names == ("b",) and both.posed_deltas.shape == response.shape


def test_tracked_jitter_samples_join_the_whitening_near_their_pose():
    from lifelike.video.posemodel import grid_interpolated

    grid = wide_grid(15.0, (60.0, 30.0))
    rotations = _image_rotations(grid[:, 0], grid[:, 1])
    rng = np.random.default_rng(4)
    jitter_poses = np.array([[0.0, 0.0], [45.0, -30.0], [-60.0, 15.0]])
    rl = SimpleNamespace(wide_rotations=rotations, wide_poses=grid[:, :2], wide_residuals=rng.normal(size=(len(grid), 478, 3)),
                         pose_residuals=np.zeros((4, 478, 3)), jitter_poses=jitter_poses,
                         jitter_residuals=rng.normal(size=(3, 478, 3)))
    # the bilinear interpolation on the nominal grid is exact at its nodes and linear between them
    np.testing.assert_allclose(grid_interpolated(grid[:, :2], rl.wide_residuals, grid[[5, 9], :2]), rl.wide_residuals[[5, 9]])
    half = grid_interpolated(grid[:, :2], rl.wide_residuals, np.array([[-52.5, -30.0]]))[0]
    np.testing.assert_allclose(half, 0.5 * (rl.wide_residuals[0] + rl.wide_residuals[5]), atol=1e-12)
    at = _image_rotations(np.array([44.0]), np.array([-29.0]))
    offsets = pose_offsets(at, rl, FRONTAL)
    noise = pose_noise_samples(at, rl, FRONTAL, offsets, count=6, jitter_count=1)
    assert noise.shape == (1, 4 + 6 + 1, 478, 3)
    # the nearest jitter sample is the one measured at yaw 45, pitch -30, nearly unscaled
    np.testing.assert_allclose(noise[0, -1], rl.jitter_residuals[1], rtol=0.05, atol=1e-9)
