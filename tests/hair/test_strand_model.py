"""Properties of the strand model, Eqs. (3.7)-(3.9) as implemented (docs/design/hair.md, "Strand model as implemented")."""

import numpy as np
import pytest

from lifelike.hair.strand_model import (SEGMENTS, growth_direction, helix_frame, strand_points, tangent_basis,
                                        taper_widths)


def _one(length=10.0, radius=0.0, theta=0.0, gravity=0.0, normal=(0.0, 0.0, -1.0), azimuth=0.0, elevation=np.pi / 2):
    n = np.array([normal], float)
    d = growth_direction(n, np.array([azimuth]), np.array([elevation]))
    frames = helix_frame(d, n)
    return strand_points(np.array([[1.0, 2.0, 3.0]]), frames, length, radius, theta, gravity)[0], d[0]


def test_root_first_and_straight_length():
    pts, d = _one(length=10.0)
    assert pts.shape == (SEGMENTS + 1, 3)
    np.testing.assert_allclose(pts[0], [1, 2, 3])
    np.testing.assert_allclose(pts[-1] - pts[0], 10.0 * d, atol=1e-12)


def test_frames_are_rotations():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = growth_direction(n, rng.uniform(-np.pi, np.pi, 50), rng.uniform(0, np.pi / 2, 50))
    r = helix_frame(d, n)
    np.testing.assert_allclose(np.einsum("sji,sjk->sik", r, r), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(r[:, :, 0], d, atol=1e-12)


@pytest.mark.parametrize("elevation", [0.0, 0.3, np.pi / 2])
def test_growth_direction_elevation(elevation):
    n = np.array([[0.3, -0.2, -0.9]])
    n /= np.linalg.norm(n)
    d = growth_direction(n, np.array([0.7]), np.array([elevation]))
    assert np.isclose(np.dot(d[0], n[0]), np.sin(elevation))
    t1, t2 = tangent_basis(n)
    assert abs(np.dot(t1[0], n[0])) < 1e-12 and abs(np.dot(t2[0], n[0])) < 1e-12


def test_coil_radius_and_turn():
    # The coil stays within 2r of the axis and makes theta * s / 2pi turns.
    pts, d = _one(length=20.0, radius=1.5, theta=0.5)
    rel = pts - pts[0]
    along = rel @ d
    off = rel - along[:, None] * d
    dist = np.linalg.norm(off, axis=1)
    assert dist.max() <= 3.0 + 1e-9 and dist.max() > 2.9
    np.testing.assert_allclose(along, 20.0 * np.arange(SEGMENTS + 1) / SEGMENTS, atol=1e-9)


def test_gravity_sags_down_and_off_the_skin():
    straight, _ = _one(length=10.0)
    sag, _ = _one(length=10.0, gravity=1.0)
    delta = sag[-1] - straight[-1]
    # g l / 2 along (0, cos 10deg, -sin 10deg): image down, toward the camera.
    np.testing.assert_allclose(delta, 5.0 * np.array([0, np.cos(np.deg2rad(10)), -np.sin(np.deg2rad(10))]), atol=1e-12)


def test_widths_taper_to_zero():
    w = taper_widths(np.array([2.0, 1.0]))
    assert w.shape == (2, SEGMENTS + 1)
    np.testing.assert_allclose(w[:, 0], [2.0, 1.0])
    np.testing.assert_allclose(w[:, -1], 0.0)
    assert np.all(np.diff(w, axis=1) < 0)
