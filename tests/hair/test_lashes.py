"""Eyelashes (sections 3.6.5, 3.7): roots sliding along the lid spline inside the fit, full lash rows."""

import numpy as np
import pytest

from lifelike.hair.fitting import StrandParameters, initial_azimuth
from lifelike.hair.lashes import (UPPER_SPAN, assign_lids, eyelid_splines_from_curves, fit_lashes, lash_rows,
                                  lash_template)
from lifelike.testing.hair import eyelash_scene
from lifelike.hair.zones import EYELASH


def _flat_sampler(xy):
    xy = np.asarray(xy, float)
    n = len(xy)
    return np.column_stack([xy, np.full(n, 50.0)]), np.tile([0.0, 0.0, -1.0], (n, 1)), np.ones(n, bool)


@pytest.fixture(scope="module")
def lid():
    # An upper lid bowed upward (smaller y in the middle), inner corner at x = 60.
    x = np.linspace(60, 240, 9)
    curve = np.column_stack([x, 100 + 0.004 * (x - 150) ** 2])
    return eyelid_splines_from_curves([curve], [True], _flat_sampler, down=(0, 1))


def _detected(lid, t, turn_deg, length_factor, curl, elevation):
    """Lashes rooted at ``c(t)``, turned ``turn_deg`` from the template and ``length_factor`` times as long."""
    n = t.size
    d2, ln = lash_template(lid, np.zeros(n, int), t)
    a = np.deg2rad(turn_deg)
    d2 = np.column_stack([np.cos(a) * d2[:, 0] - np.sin(a) * d2[:, 1], np.sin(a) * d2[:, 0] + np.cos(a) * d2[:, 1]])
    root, nrm = lid.at(np.zeros(n, int), t)
    az, _ = initial_azimuth(nrm, np.full(n, elevation), d2)
    z = np.zeros(n)
    return StrandParameters(root, nrm, az, np.full(n, elevation), length_factor * ln, z, z, np.full(n, curl), z)


def test_lid_spline_follows_its_points(lid):
    t = np.linspace(0, 1, 11)
    p, n = lid.at(np.zeros(11, int), t)
    np.testing.assert_allclose(p[:, 1], 100 + 0.004 * (p[:, 0] - 150) ** 2, atol=0.05)
    assert np.all(np.diff(p[:, 0]) > 0)  # t runs from the inner to the outer corner
    assert np.all(lid.outward_at(np.zeros(11, int), t)[:, 1] < 0)  # an upper lid's outside is up
    back_lid, back_t, dist = lid.closest(p[:, :2])
    np.testing.assert_allclose(back_t, t, atol=1e-3)
    assert dist.max() < 1e-6


def test_lash_roots_slide_along_the_lid_to_the_truth():
    """Slanted lashes whose first 15-40 % is hidden by the lid: the lid point nearest each trace is
    px off the true root; with the root's lid parameter t in the optimisation the fit recovers it."""
    scene = eyelash_scene(np.random.default_rng(0), per_lid=8)
    which, t0, keep = assign_lids(scene.lids, list(scene.observed))
    assert keep.all() and np.array_equal(which, scene.lid)
    foot = scene.lids.at(which, t0)[0]
    assert np.linalg.norm(foot - scene.roots, axis=1).mean() > 1.5
    fit, t = fit_lashes(scene.observed, scene.lids, which, t0, scene.elevation)
    assert np.abs(t - scene.t).max() < 0.01
    root_err = np.linalg.norm(fit.roots - scene.roots, axis=1)
    assert root_err.mean() < 0.15 and root_err.max() < 0.6
    for v in range(4):  # each lid line's shared curl (lower lids: it trades off with length, 0.02-0.14 off)
        assert fit.gravity[which == v][0] == pytest.approx(scene.curl[v], abs=0.2)
    err = np.linalg.norm(fit.points() - scene.points, axis=2).mean(axis=1)
    assert err.mean() < 0.3
    # Without the slide (t fixed at the nearest lid point, i.e. snapping afterwards) the strands are off.
    fixed, _ = fit_lashes(scene.observed, scene.lids, which, t0, scene.elevation, slide=0.0)
    assert np.linalg.norm(fixed.points() - scene.points, axis=2).mean() > 5 * err.mean()


def test_lid_edges_and_inward_traces_are_not_lashes(lid):
    t = np.array([0.5, 0.5, 0.5])
    p = lid.at(np.zeros(3, int), t)[0][:, :2]
    along = np.stack([p[0], p[0] + [15.0, 0.5]])  # runs with the lid: its edge
    inward = np.stack([p[1], p[1] + [0.0, 15.0]])  # into the eye
    lash = np.stack([p[2], p[2] + [2.0, -15.0]])
    _, _, keep = assign_lids(lid, [along, inward, lash])
    np.testing.assert_array_equal(keep, [False, False, True])


def test_lash_rows_take_detected_orientation_and_size(lid):
    elev = np.deg2rad(50)
    plain = lash_rows(lid, np.random.default_rng(1), elevation=elev, width=1.0, counts=(120, 60))
    assert plain.n_strands == 120 and np.all(plain.region == EYELASH) and plain.added.all()
    assert UPPER_SPAN[0] <= lid.closest(plain.roots[:, :2])[1].min()
    # Detected lashes turned 15 degrees from the template and 1.4 times longer.
    t_fit = np.linspace(0.3, 0.8, 6)
    det = _detected(lid, t_fit, 15.0, 1.4, -1.0, elev)
    rows = lash_rows(lid, np.random.default_rng(1), elevation=elev, width=1.0, counts=(120, 60),
                     fitted=det, fitted_lid=np.zeros(6, int), fitted_t=t_fit, jitter_deg=0.0, length_spread=0.0)
    w = 6 / (6 + 3.0)  # shrinkage toward the template
    t_rows = lid.closest(rows.roots[:, :2])[1]
    d_t, l_t = lash_template(lid, np.zeros(rows.n_strands, int), t_rows)
    np.testing.assert_allclose(rows.length / l_t, 1.4 ** w, rtol=1e-6)
    np.testing.assert_allclose(rows.gravity, -0.6 + w * (-1.0 + 0.6), rtol=1e-6)
    turned = np.degrees(np.arctan2(np.cross(d_t, rows.direction[:, :2]), np.sum(d_t * rows.direction[:, :2], axis=1)))
    assert np.median(turned) == pytest.approx(15.0 * w, abs=1.5)
    # Each detected lash takes the place of the nearest template lash: the lid keeps its count.
    assert rows.n_strands + 6 == 120


def test_lash_rows_ignore_detections_far_off_the_template(lid):
    """A 'lash' 80 degrees off the template (a lid crease) does not turn or stretch the row."""
    elev = np.deg2rad(50)
    t_det = np.array([0.4, 0.6])
    crease = _detected(lid, t_det, 80.0, 2.0, -2.0, elev)
    rows = lash_rows(lid, np.random.default_rng(1), elevation=elev, width=1.0, fitted=crease,
                     fitted_lid=np.zeros(2, int), fitted_t=t_det, jitter_deg=0.0, length_spread=0.0)
    t_rows = lid.closest(rows.roots[:, :2])[1]
    d_t, l_t = lash_template(lid, np.zeros(rows.n_strands, int), t_rows)
    np.testing.assert_allclose(rows.length, l_t, rtol=1e-6)
    np.testing.assert_allclose(rows.gravity, -0.6)
    assert np.all(np.sum(d_t * rows.direction[:, :2], axis=1) / np.linalg.norm(rows.direction[:, :2], axis=1) > 0.999)
