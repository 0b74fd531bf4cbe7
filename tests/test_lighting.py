"""Lighting fit (Eq. (2.1)) on renders with known light and a textured albedo."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lifelike.errors import NoFaceError
from lifelike.lighting import fit_lighting, low_frequency_albedo, relight, residual
from lifelike.render import rasterize
from lifelike.render.sh import directional_light, shading
from lifelike.testing.faces import render_face, sample_identity, skin_albedo, to_image_space
from lifelike.types import Mesh

def random_light(rng):
    """Ambient plus one distant light from within 60 degrees of the camera axis."""
    d = rng.normal(size=3)
    d[2] = -abs(d[2]) - 0.6
    return directional_light(d, colour=rng.uniform(0.5, 0.8, 3), ambient=rng.uniform(0.2, 0.4))


def coefficient_error(lighting, l_true, albedo_true_mean):
    """||l_est - l_true|| / ||l_true|| once both share the albedo normalisation.

    The fit reports ``l`` for an albedo whose mean over the mask is ``skin_albedo``; the truth
    has mean ``albedo_true_mean``. ``rho s`` is all an image can tell, so rescale per channel.
    """
    l = lighting.coefficients * (lighting.skin_albedo / albedo_true_mean)[:, None]
    return float(np.linalg.norm(l - l_true) / np.linalg.norm(l_true))


def sphere_scene(size, rng):
    s = trimesh.creation.icosphere(subdivisions=5, radius=0.42 * size)
    mesh = Mesh(s.vertices + [size / 2, size / 2, size], s.faces.astype(np.int64))
    render = render_face(mesh, size, size, random_light(rng), skin_albedo(size, size, rng))
    return render, render.mask


@pytest.fixture(scope="module")
def ict(ict_model):
    return ict_model


def face_scene(model, size, rng):
    vertices, _ = to_image_space(sample_identity(model, rng), size, size, face_fraction=0.8)
    mesh = Mesh(vertices, model.triangles)
    render = render_face(mesh, size, size, random_light(rng), skin_albedo(size, size, rng))
    frags = rasterize(vertices, model.triangles, size, size)
    face = (model.triangles < model.face_vertices).all(axis=1)
    return render, render.mask & face[np.maximum(frags.triangle, 0)]


def corrupt(render, mask, rng, fraction=0.05):
    """Paint specular highlights (white) and dark hair strokes over ``fraction`` of the mask."""
    image = render.image.copy()
    ys, xs = np.nonzero(mask)
    target = int(fraction * ys.size)
    bad = np.zeros(mask.shape, bool)
    while (bad & mask).sum() < target:
        i = rng.integers(ys.size)
        y, x = ys[i], xs[i]
        if rng.random() < 0.5:  # a round highlight
            r = rng.integers(3, 7)
            yy, xx = np.ogrid[: mask.shape[0], : mask.shape[1]]
            bad |= (yy - y) ** 2 + (xx - x) ** 2 <= r * r
        else:  # a hair strand: a thin dark line
            t = np.linspace(0, 1, 60)
            angle = rng.uniform(0, np.pi)
            px = np.clip((x + 40 * t * np.cos(angle)).astype(int), 0, mask.shape[1] - 1)
            py = np.clip((y + 40 * t * np.sin(angle)).astype(int), 0, mask.shape[0] - 1)
            bad[py, px] = True
            bad[np.clip(py + 1, 0, mask.shape[0] - 1), px] = True
    highlight = bad & (rng.random(mask.shape) < 0.5)
    image[bad] = 0.05
    image[highlight] = 1.0
    return image, (bad & mask).mean() / mask.mean()


def test_constant_albedo_is_recovered_exactly():
    rng = np.random.default_rng(11)
    size = 160
    s = trimesh.creation.icosphere(subdivisions=4, radius=0.4 * size)
    mesh = Mesh(s.vertices + [size / 2, size / 2, size], s.faces.astype(np.int64))
    albedo = np.ones((size, size, 3), np.float32) * np.float32([0.7, 0.5, 0.4])
    l_true = random_light(rng)
    r = render_face(mesh, size, size, l_true, albedo)
    lt = fit_lighting(r.image, r.normals, r.mask, prior_weight=0.0)
    assert coefficient_error(lt, l_true, albedo[r.mask].mean(0)) < 2e-3
    assert lt.residual_rms < 2e-3


def test_sphere_light_within_5_percent_typically():
    # On a sphere the shading is a smooth function of image position, so the part of the
    # albedo's blotches that happens to look like the 9 SH images is indistinguishable from
    # light: the error is that chance projection (1.5-6% over seeds for this texture), not a
    # fitting failure. So the claim is statistical: median under 4%, none over 7%.
    errors = []
    for seed in range(5):
        r, mask = sphere_scene(400, np.random.default_rng(seed))
        lt = fit_lighting(r.image, r.normals, mask)
        errors.append(coefficient_error(lt, r.coefficients, r.albedo[mask].mean(0)))
        assert 1 <= lt.iterations <= 20
    assert np.median(errors) < 0.04 and max(errors) < 0.07, errors


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ict_face_light_within_5_percent(ict, seed):
    rng = np.random.default_rng(100 + seed)
    r, mask = face_scene(ict, 300, rng)
    lt = fit_lighting(r.image, r.normals, mask)
    err = coefficient_error(lt, r.coefficients, r.albedo[mask].mean(0))
    assert err < 0.05, err
    # The de-lit albedo is the true albedo up to the normalisation scale.
    scale = r.albedo[mask].mean(0) / lt.skin_albedo
    rel = np.abs(lt.albedo[mask] * scale - r.albedo[mask]) / r.albedo[mask]
    assert np.median(rel) < 0.03


@pytest.mark.parametrize("seed", [0, 1])
def test_highlights_and_hair_do_not_move_the_light(ict, seed):
    rng = np.random.default_rng(200 + seed)
    r, mask = face_scene(ict, 300, rng)
    image, fraction = corrupt(r, mask, rng)
    assert fraction >= 0.05
    lt = fit_lighting(image, r.normals, mask)
    assert coefficient_error(lt, r.coefficients, r.albedo[mask].mean(0)) < 0.05


def test_sphere_robust_to_corruption():
    rng = np.random.default_rng(50)
    r, mask = sphere_scene(400, rng)
    image, fraction = corrupt(r, mask, rng)
    assert fraction >= 0.05
    robust = fit_lighting(image, r.normals, mask)
    plain = fit_lighting(image, r.normals, mask, robust=False)
    err = coefficient_error(robust, r.coefficients, r.albedo[mask].mean(0))
    assert err < 0.05
    assert coefficient_error(plain, r.coefficients, r.albedo[mask].mean(0)) > 1.5 * err


def test_relight_and_residual_reproduce_the_image():
    rng = np.random.default_rng(3)
    r, mask = sphere_scene(200, rng)
    lt = fit_lighting(r.image, r.normals, mask)
    again = relight(lt, r.normals)
    np.testing.assert_allclose(again[mask], r.image[mask], atol=2e-3)  # per-pixel albedo: exact
    res = residual(r.image, r.normals, lt, mask)
    assert np.all(res[~mask] == 0)
    # What a low-frequency albedo cannot explain is the texture: pores and freckles, a few %.
    assert 0.003 < np.sqrt(np.mean(res[mask] ** 2)) < 0.05
    # A shading change the normals do not explain (a groove) shows up in the residual.
    groove = mask & (np.abs(np.arange(200)[None, :] - 100) < 2)
    dark = r.image.copy()
    dark[groove] *= 0.7
    res2 = residual(dark, r.normals, lt, mask)
    assert res2[groove].mean() < res[groove].mean() - 0.08
    np.testing.assert_allclose(shading(r.normals[mask], lt.coefficients) * lt.albedo[mask], again[mask])


def test_low_frequency_albedo_is_a_normalised_average():
    mask = np.zeros((60, 80), bool)
    mask[10:50, 10:70] = True
    albedo = np.zeros((60, 80, 3))
    albedo[mask] = [0.6, 0.4, 0.3]
    albedo[~mask] = 5.0  # outside the mask: must not bleed in
    out = low_frequency_albedo(albedo, mask, 6.0)
    np.testing.assert_allclose(out[mask], np.broadcast_to([0.6, 0.4, 0.3], (mask.sum(), 3)), rtol=1e-5)
    assert np.all(out[~mask] == 0)


def test_inputs_are_checked():
    img = np.zeros((20, 20, 3))
    n = np.zeros((20, 20, 3))
    n[..., 2] = -1
    with pytest.raises(NoFaceError):
        fit_lighting(img, n, np.zeros((20, 20), bool))
    with pytest.raises(ValueError):
        fit_lighting(img, n[:10], np.ones((20, 20), bool))
