"""Fitting the strand model (section 3.6): the thesis's synthetic protocol and planted hairs."""

import numpy as np
import pytest

from lifelike.hair.fitting import cluster_hairs, coil_turn_estimate, fit_groups, fit_strands
from lifelike.hair.orientation import orientation_maps
from lifelike.hair.solver import resample_arclength
from lifelike.hair.strand_model import growth_direction, helix_frame, strand_points
from lifelike.testing.hair import draw_strands, half_sphere_strands
from lifelike.hair.tracing import orient_from_landmark, trace_hairs


def test_half_sphere_protocol_recovers_points():
    truth = half_sphere_strands(np.random.default_rng(3), per_band=3)
    fit = fit_strands(truth.points[..., :2], truth.roots, truth.normals, np.pi / 2)
    err = np.linalg.norm(fit.points() - truth.points, axis=2).mean(axis=1)
    assert err.mean() <= 0.005
    assert np.median(err) < 1e-4


def test_coil_turn_estimate():
    truth = half_sphere_strands(np.random.default_rng(1), per_band=2)
    curly = truth.radius > 0.004
    est = coil_turn_estimate(truth.points[curly, :, :2])
    assert np.median(np.abs(est - np.abs(truth.theta[curly]))) < 0.02


def _draw(points_2d, size=240):
    return draw_strands(np.full((size, size, 3), 0.8, np.float32), [points_2d], [1.2], (0.15, 0.1, 0.08))[0]


def _planted(length, radius, theta):
    n = np.array([[0.0, 0.0, -1.0]])
    d = growth_direction(n, np.array([0.35]), np.array([0.0]))  # in the image plane
    frames = helix_frame(d, n)
    pts = strand_points(np.array([[40.0, 60.0, 0.0]]), frames, length, radius, theta, 0.0)
    return n, pts


@pytest.mark.parametrize("radius,theta", [(0.0, 0.0), (2.0, 0.6)])
def test_planted_straight_and_curly_strand_traced_and_fitted(radius, theta):
    n, pts = _planted(150.0, radius, theta)
    img = _draw(pts[0, :, :2])
    maps = orientation_maps(img, np.ones(img.shape[:2], bool), face_px=500)
    paths = trace_hairs(maps.hair, maps.orientation)
    longest = max(paths, key=len)
    assert len(longest) > 120  # traced root to tip as one hair
    path = orient_from_landmark([longest], np.array([[0.0, 0.0]]))[0]
    assert np.linalg.norm(path[0] - pts[0, 0, :2]) < 7 and np.linalg.norm(path[-1] - pts[0, -1, :2]) < 7
    obs = resample_arclength(path[None], 26)
    root = np.array([[*path[0], 0.0]])
    fit = fit_strands(obs, root, n, 0.0, correspondence="arclength")
    assert fit.length[0] == pytest.approx(150.0, rel=0.05)
    assert fit.radius[0] == pytest.approx(radius, abs=0.6)
    if radius > 0:
        assert abs(fit.theta[0]) == pytest.approx(theta, abs=0.06)
    err = np.linalg.norm(fit.points()[0, :, :2] - pts[0, :, :2], axis=1).mean()
    assert err < 2.0


def test_group_fit_shares_curl_and_keeps_lengths():
    rng = np.random.default_rng(0)
    t = 30
    n = np.tile([[0.0, 0.0, -1.0]], (t, 1))
    az = rng.uniform(-0.3, 0.3, t) + np.pi / 2
    length = rng.uniform(20, 40, t)
    d = growth_direction(n, az, np.zeros(t))
    roots = np.column_stack([rng.uniform(0, 200, (t, 2)), np.zeros(t)])
    pts = strand_points(roots, helix_frame(d, n), length, 1.0, 0.5, 0.2)
    obs = resample_arclength(pts[..., :2], 26)
    groups = np.repeat([0, 1], t // 2)
    fit = fit_groups(obs, roots, n, np.zeros(t), groups)
    np.testing.assert_allclose(fit.length, length, rtol=0.1)
    assert np.all(fit.radius == fit.radius[0]) or len(set(np.round(fit.radius, 9))) <= 2
    again = fit_groups(obs, roots, n, np.zeros(t), groups, n_jobs=2, chunk=1)
    np.testing.assert_array_equal(again.length, fit.length)  # deterministic whatever the split


def test_kmeans_groups_deterministic():
    f = np.random.default_rng(0).normal(size=(200, 4))
    a = cluster_hairs(f, 10, np.random.default_rng(5))
    b = cluster_hairs(f, 10, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert a.max() == 9
    assert cluster_hairs(f[:3], 10, np.random.default_rng(5)).max() <= 2
