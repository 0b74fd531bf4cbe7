"""The dense intrinsic method: pigment is split from grey shading, gradients integrate, furrows sink."""

import numpy as np
import pytest

from lifelike.detail import recover_detail
from lifelike.detail.intrinsic import chroma_split, dense_relief, poisson_dirichlet


def test_chroma_split_removes_pigment_and_keeps_grey_shading():
    rng = np.random.default_rng(3)
    h = w = 96
    shading = 0.05 * np.sin(np.arange(w) / 3.0)[None, :] * np.ones((h, 1))  # grey: the same in every channel
    pigment = rng.normal(0, 0.08, (h, w))
    # melanin-like: darker pixels are also redder (log R falls less than log G and log B)
    e = shading[..., None] + pigment[..., None] * np.array([0.5, 1.0, 1.3])
    region = np.ones((h, w), bool)
    s, beta = chroma_split(e, region)
    assert np.corrcoef(s.ravel(), shading.ravel())[0, 1] > 0.99
    assert np.abs(s - shading).std() < 0.05 * np.abs(e.mean(axis=2) - shading).std()


def test_dirichlet_poisson_integrates_an_exact_gradient_field():
    yy, xx = np.mgrid[0:80, 0:100].astype(float)
    z = np.exp(-((xx - 50) ** 2 + (yy - 40) ** 2) / 80.0)
    p = np.zeros_like(z)
    q = np.zeros_like(z)
    p[:, 1:-1] = 0.5 * (z[:, 2:] - z[:, :-2])
    q[1:-1, :] = 0.5 * (z[2:, :] - z[:-2, :])
    got = poisson_dirichlet(p, q)
    assert np.abs(got - z).max() < 0.02


@pytest.fixture(scope="module")
def intrinsic_results(make_sphere_scene):
    out = {}
    for name, kw in (("furrows", {}), ("free", {"furrows": False}), ("flat", {"furrows": False, "textured": False})):
        s = make_sphere_scene(**kw)
        out[name] = (s, recover_detail(s["image"], s["surface"], s["lighting"], s["masks"], method="intrinsic"))
    return out


def test_intrinsic_relief_sinks_the_planted_furrows(intrinsic_results):
    s, r = intrinsic_results["furrows"]
    fur = s["labels"] >= 0
    dz, truth = r.displacement[fur], s["dz"][fur]
    # measured 0.86 and 0.19: the shape is right, the depth a fifth (the method's known weakness)
    assert np.corrcoef(dz, truth)[0, 1] > 0.75
    assert np.sum(dz * truth) / np.sum(truth**2) > 0.1
    assert r.n_wrinkles > 0


def test_intrinsic_invents_little_relief_on_freckled_furrow_free_skin(intrinsic_results):
    s, r = intrinsic_results["furrows"]
    free_s, free_r = intrinsic_results["free"]
    on_furrows = np.sqrt(np.mean(r.displacement[s["labels"] >= 0] ** 2))
    invented = np.sqrt(np.mean(free_r.displacement[free_s["surface"].mask] ** 2))
    assert invented < 0.25 * on_furrows  # measured 12 %
    flat_s, flat_r = intrinsic_results["flat"]
    assert np.abs(flat_r.displacement).max() < 0.05  # pixels; measured 0.012


def test_dense_relief_is_scaled_by_its_amplitude_and_stays_in_its_region(make_sphere_scene):
    from lifelike.detail._shading import gradients_from_normals

    s = make_sphere_scene(size=192)
    p0, q0 = gradients_from_normals(s["surface"].normals)
    region = s["surface"].mask
    mm = s["mm"]
    relief = dense_relief(s["image"].astype(np.float64), p0, q0, s["lighting"].coefficients, region, region, mm)
    assert relief.alpha in (0.0, 0.25, 0.5, 0.75, 1.0)  # the line search's steps
    assert relief.dz.shape == region.shape and np.all(relief.dz[~region] == 0.0)
    assert relief.shading_residual.shape == region.shape and relief.beta.shape == (2,)
    assert relief.alpha > 0 and np.abs(relief.dz).max() > 0  # the planted furrows are relief worth keeping
