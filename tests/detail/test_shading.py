"""Eq. (2.1)'s shading as the detail solvers evaluate it: the quadratic form equals the SH basis
product, and its analytic derivatives in the depth gradients equal central differences."""

from __future__ import annotations

import numpy as np

from lifelike.detail._shading import normals_from_gradients, shade_gradients, shade_jacobian
from lifelike.render.sh import sh_basis


def _case():
    rng = np.random.default_rng(5)
    p, q = rng.normal(0.0, 0.6, (40, 30)), rng.normal(0.0, 0.6, (40, 30))
    return p, q, rng.normal(0.0, 1.0, (3, 9))


def test_shading_equals_the_sh_basis_product():
    p, q, coef = _case()
    expected = sh_basis(normals_from_gradients(p, q)) @ coef.T
    assert shade_gradients(p, q, coef).shape == (40, 30, 3)
    assert np.allclose(shade_gradients(p, q, coef), expected, rtol=0, atol=1e-12)
    s, _, _ = shade_jacobian(p, q, coef)
    assert np.allclose(s, expected, rtol=0, atol=1e-12)


def test_jacobian_equals_central_differences():
    p, q, coef = _case()
    _, s_p, s_q = shade_jacobian(p, q, coef)
    h = 1e-6
    d_p = (shade_gradients(p + h, q, coef) - shade_gradients(p - h, q, coef)) / (2 * h)
    d_q = (shade_gradients(p, q + h, coef) - shade_gradients(p, q - h, coef)) / (2 * h)
    assert np.allclose(s_p, d_p, rtol=0, atol=1e-6) and np.allclose(s_q, d_q, rtol=0, atol=1e-6)
