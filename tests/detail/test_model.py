"""Per-wrinkle model (section 2.4.2, Eqs. (2.2)-(2.8)) against exact geometry."""

import numpy as np
import pytest

from lifelike.detail.model import closest_point, detail_map_values, fit_parabola, wrinkle_geometry


def test_fit_parabola_recovers_coefficients():
    u = np.linspace(100, 160, 40)
    a, b, c = 0.01, -2.5, 300.0
    fa, fb, fc = fit_parabola(u, a * u * u + b * u + c)
    assert fa == pytest.approx(a, rel=1e-6) and fb == pytest.approx(b, rel=1e-6) and fc == pytest.approx(c, rel=1e-6)


@pytest.mark.parametrize("a", [0.0, 1e-9, 0.02, -0.05])
def test_closest_point_matches_brute_force(a):
    rng = np.random.default_rng(0)
    b, c = 0.3, 5.0
    u0 = rng.uniform(-10, 10, 50)
    v0 = a * u0 * u0 + b * u0 + c + rng.uniform(-3, 3, 50)
    up = closest_point(a, b, c, u0, v0)
    grid = np.linspace(-40, 40, 400001)
    fg = a * grid * grid + b * grid + c
    for i in range(len(u0)):
        best = np.min(np.hypot(grid - u0[i], fg - v0[i]))
        got = np.hypot(up[i] - u0[i], a * up[i] ** 2 + b * up[i] + c - v0[i])
        assert got <= best + 1e-3


def test_detail_map_normalised_with_minimum_on_curve_near_centroid():
    # a vertical furrow (dominant derivative in x -> axes swapped): x = 0.004 (y - 50)^2 + 20
    ys, xs = np.mgrid[20:81, 14:27]
    curve_x = 0.004 * (ys - 50) ** 2 + 20
    keep = np.abs(xs - curve_x) <= 3
    pix = np.column_stack([xs[keep], ys[keep]])
    g = wrinkle_geometry(pix, swapped=True)
    assert g.a == pytest.approx(0.004, abs=1e-3)
    dt = detail_map_values(g.d_p, g.d_c, g.height, g.width)
    assert np.array_equal(g.detail_map(), dt)
    assert dt.min() == pytest.approx(-1.0) and dt.max() == pytest.approx(1.0)
    x_min, y_min = pix[np.argmin(dt)]
    assert abs(x_min - (0.004 * (y_min - 50) ** 2 + 20)) <= 1.0  # on the curve
    assert np.hypot(x_min - g.centroid[0], y_min - g.centroid[1]) <= 3.0  # near the centroid
    assert g.width == pytest.approx(3.0, abs=0.6)
    assert g.height == pytest.approx(30.0, abs=2.0)


def test_straight_line_cluster_has_zero_curvature():
    pix = np.column_stack([np.arange(10, 40), np.full(30, 7)])
    g = wrinkle_geometry(pix, swapped=False)
    assert abs(g.a) < 1e-9 and np.allclose(g.d_p, 0, atol=1e-9)
