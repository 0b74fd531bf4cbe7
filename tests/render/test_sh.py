"""Spherical-harmonics basis and shading (Eq. (2.1)) tests."""

from __future__ import annotations

import numpy as np
import pytest

from lifelike.render.sh import LAMBERT_BANDS, directional_light, sh_basis, shade, shading


def _sphere_quadrature(n_theta=200, n_phi=400):
    """Gauss-Legendre in cos(theta) x uniform in phi: exact for polynomials of low degree."""
    u, wu = np.polynomial.legendre.leggauss(n_theta)
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    uu, pp = np.meshgrid(u, phi, indexing="ij")
    s = np.sqrt(1 - uu**2)
    n = np.stack([s * np.cos(pp), s * np.sin(pp), uu], axis=-1).reshape(-1, 3)
    w = (wu[:, None] * np.full(n_phi, 2 * np.pi / n_phi)).reshape(-1)
    return n, w


def test_basis_is_orthonormal_on_the_sphere():
    n, w = _sphere_quadrature()
    Y = sh_basis(n)
    gram = (Y * w[:, None]).T @ Y
    np.testing.assert_allclose(gram, np.eye(9), atol=1e-10)


def test_basis_rotates_within_bands():
    # Under a rotation each band maps to itself: the band's energy sum_m Y_lm^2 is invariant.
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    a, b = sh_basis(n) ** 2, sh_basis(n @ q.T) ** 2
    for band in (slice(0, 1), slice(1, 4), slice(4, 9)):
        np.testing.assert_allclose(a[:, band].sum(1), b[:, band].sum(1), rtol=1e-12)
    np.testing.assert_allclose(a[:, 4:9].sum(1), 5 / (4 * np.pi))


def test_shade_is_linear_in_coefficients_and_albedo():
    rng = np.random.default_rng(1)
    n = rng.normal(size=(7, 5, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    l1, l2 = rng.normal(size=(3, 9)), rng.normal(size=(3, 9))
    rho = rng.uniform(0.2, 0.9, (7, 5, 3))
    np.testing.assert_allclose(shade(n, 2 * l1 - 3 * l2, rho), 2 * shade(n, l1, rho) - 3 * shade(n, l2, rho))
    np.testing.assert_allclose(shade(n, l1, rho), rho * shading(n, l1))
    # One row for all channels, one albedo for all pixels.
    np.testing.assert_allclose(shade(n, l1[0], (0.5, 0.5, 0.5))[..., 2], 0.5 * (sh_basis(n) @ l1[0]))
    with pytest.raises(ValueError):
        shade(n, np.zeros(8), rho)


def test_directional_light_approximates_the_clamped_cosine():
    n, w = _sphere_quadrature(60, 120)
    d = np.array([0.3, -0.5, -0.8])
    d /= np.linalg.norm(d)
    l = directional_light(d, colour=(1.0, 0.5, 0.25), ambient=0.1)
    s = shading(n, l)
    exact = np.maximum(n @ d, 0)[:, None] * [1.0, 0.5, 0.25] + 0.1
    # 9 terms keep a point light's clamped cosine to 0.036 RMS (of its peak 1) over the sphere.
    rms = np.sqrt(np.sum(w[:, None] * (s - exact) ** 2, axis=0) / (4 * np.pi))
    assert np.all(rms < 0.04 * np.array([1.0, 0.5, 0.25]) + 1e-3)
    # The projection is exact: the SH coefficients of max(0, n.d) are A_l Y_lm(d).
    proj = (sh_basis(n) * w[:, None]).T @ np.maximum(n @ d, 0)
    np.testing.assert_allclose(proj, LAMBERT_BANDS * sh_basis(d), atol=2e-3)
