"""The per-pixel linearised shape-from-shading solver (measured alternative, docs/DESIGN.md)."""

import numpy as np
from scipy import ndimage as ndi

from lifelike.detail._shading import gradients_from_normals
from lifelike.detail.sfs import grid_operators, solve_relief


def test_operators_are_central_differences_with_zero_outside():
    region = np.zeros((5, 6), bool)
    region[1:4, 1:5] = True
    index, dx, dy, lap = grid_operators(region)
    field = np.arange(30, dtype=float).reshape(5, 6)
    x = field[region]
    gx = (dx @ x).reshape(3, 4)
    assert np.allclose(gx[:, 1:-1], 1.0)  # interior: (f[c+1] - f[c-1]) / 2
    assert np.allclose(gx[:, 0], 0.5 * field[1:4, 2])  # left neighbour outside counts as 0
    assert np.allclose((lap @ np.ones(region.sum())).reshape(3, 4)[1, 1:3], 0.0)


def test_solve_recovers_furrows_given_the_true_albedo(make_sphere_scene):
    s = make_sphere_scene(size=256)
    p0, q0 = gradients_from_normals(s["surface"].normals)
    wri = s["labels"] >= 0
    band = ndi.binary_dilation(wri, iterations=3) & s["surface"].mask
    dz = solve_relief(s["image"], s["lighting"].albedo.astype(float), p0, q0, s["lighting"].coefficients, band,
                      lam_bend=0.002, lam_zero=1e-5, iterations=3)
    err0 = np.mean(np.abs(s["dz"][wri]))
    assert np.mean(np.abs(s["dz"] - dz)[wri]) < 0.4 * err0
    assert np.all(dz[~band] == 0)


def test_analytic_shading_jacobian_matches_central_differences():
    from lifelike.detail._shading import shade_gradients, shade_jacobian

    rng = np.random.default_rng(0)
    coef = rng.normal(size=(3, 9))
    p, q = rng.normal(size=(2, 200)) * 0.7
    s, s_p, s_q = shade_jacobian(p, q, coef)
    e = 1e-5
    assert np.allclose(s, shade_gradients(p, q, coef), atol=1e-12)
    assert np.allclose(s_p, (shade_gradients(p + e, q, coef) - shade_gradients(p - e, q, coef)) / (2 * e), atol=1e-8)
    assert np.allclose(s_q, (shade_gradients(p, q + e, coef) - shade_gradients(p, q - e, coef)) / (2 * e), atol=1e-8)
