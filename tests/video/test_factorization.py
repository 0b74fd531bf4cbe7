"""Rigid factorisation: rank-3 recovery up to a similarity, missing data, metric upgrade."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lifelike.video.factorization import factorize, measurement_matrix
from lifelike.video.procrustes import procrustes_error, similarity_procrustes, weak_perspective_fit


def _scene(rng, f=30, n=3000, noise=0.5, missing=0.05, translate=True):
    shape = rng.normal(size=(n, 3)) * [60.0, 80.0, 30.0]
    rot = Rotation.from_euler("yxz", rng.uniform(-1, 1, (f, 3)) * np.radians([30, 20, 10])).as_matrix()
    scale = rng.uniform(0.8, 1.2, f)
    shift = rng.uniform(100, 300, (f, 2)) if translate else np.full((f, 2), 200.0)
    x = scale[:, None, None] * np.einsum("fij,nj->fni", rot[:, :2], shape) + shift[:, None]
    x += rng.normal(scale=noise, size=x.shape)
    x[rng.random((f, n)) < missing] = np.nan
    return shape, rot, scale, x


def _best_of_reflections(estimate, truth):
    return min(procrustes_error(estimate, truth), procrustes_error(estimate * [1, 1, -1], truth))


@pytest.mark.parametrize("seed", [0, 1])
def test_rank3_recovery_up_to_similarity_with_missing_entries(seed):
    rng = np.random.default_rng(seed)
    shape, rot, scale, x = _scene(rng)
    fac = factorize(x)
    # Orthographic views cannot tell a shape from its depth mirror: one of the two must be exact.
    assert _best_of_reflections(fac.shape, shape) < 0.002
    assert fac.rms == pytest.approx(np.sqrt(2) * 0.5, rel=0.1)
    # Scales are recovered up to one global factor.
    ratio = fac.scales / scale
    assert np.ptp(ratio) / ratio.mean() < 0.01


def test_relative_rotations_match_truth():
    rng = np.random.default_rng(3)
    shape, rot, _, x = _scene(rng, missing=0.0)
    fac = factorize(x)
    est = fac.shape if procrustes_error(fac.shape, shape) < procrustes_error(fac.shape * [1, 1, -1], shape) else None
    if est is None:  # mirrored solution: the rotations are D R D
        d = np.diag([1.0, 1.0, -1.0])
        rots = d @ fac.rotations @ d
    else:
        rots = fac.rotations
    rel_est = rots @ np.transpose(rots[:1], (0, 2, 1))
    rel_true = rot @ np.transpose(rot[:1], (0, 2, 1))
    angle = np.degrees(Rotation.from_matrix(np.transpose(rel_est, (0, 2, 1)) @ rel_true).magnitude())
    assert angle.max() < 0.5


def test_plain_svd_case_equals_robust_case_without_outliers():
    rng = np.random.default_rng(4)
    shape, _, _, x = _scene(rng, missing=0.0, noise=0.2)
    a = factorize(x, robust_iterations=0)
    b = factorize(x, robust_iterations=2)
    assert _best_of_reflections(a.shape, shape) < 0.001
    assert _best_of_reflections(b.shape, shape) < 0.001


def test_robust_passes_resist_gross_outliers():
    rng = np.random.default_rng(5)
    shape, _, _, x = _scene(rng, missing=0.0)
    bad = rng.random(x.shape[:2]) < 0.03
    x[bad] += rng.normal(scale=40.0, size=(bad.sum(), 2))
    plain = _best_of_reflections(factorize(x, robust_iterations=0).shape, shape)
    robust = _best_of_reflections(factorize(x, robust_iterations=3).shape, shape)
    assert robust < 0.5 * plain
    assert robust < 0.005


def test_measurement_matrix_layout():
    pts = np.arange(2 * 3 * 2, dtype=float).reshape(2, 3, 2)
    w = measurement_matrix(pts)
    assert w.shape == (4, 3)
    np.testing.assert_array_equal(w[0], pts[0, :, 0])
    np.testing.assert_array_equal(w[3], pts[1, :, 1])


def test_too_small_input_is_refused():
    with pytest.raises(ValueError):
        factorize(np.zeros((2, 10, 2)))


def test_weak_perspective_fit_recovers_a_known_pose():
    rng = np.random.default_rng(6)
    shape = rng.normal(size=(68, 3)) * [50, 60, 25]
    rot = Rotation.from_euler("yxz", [[25, -15, 8], [-30, 10, -5]], degrees=True).as_matrix()
    x = 1.7 * np.einsum("fij,nj->fni", rot[:, :2], shape) + [[[320, 240]], [[300, 200]]]
    r, s, t, rms = weak_perspective_fit(shape, x)
    np.testing.assert_allclose(s, 1.7, rtol=1e-6)
    assert rms.max() < 1e-6
    # Up to the Necker ambiguity, the first two rows are exact.
    np.testing.assert_allclose(r[:, :2], rot[:, :2], atol=1e-6)


def test_similarity_procrustes_is_exact_and_proper():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(50, 3))
    rot = Rotation.random(random_state=1).as_matrix()
    b = 2.5 * a @ rot.T + [1, 2, 3]
    r, s, t = similarity_procrustes(a, b[None])
    np.testing.assert_allclose(r[0], rot, atol=1e-9)
    assert s[0] == pytest.approx(2.5)
    assert np.linalg.det(r[0]) == pytest.approx(1.0)
    # A mirrored target is fitted with a proper rotation (and a residual), never a reflection.
    r2, _, _ = similarity_procrustes(a, (b * [1, 1, -1])[None])
    assert np.linalg.det(r2[0]) == pytest.approx(1.0)
