"""refine_mesh on a user's own topology (ICT face in a known camera), and the output maps."""

import numpy as np
import pytest

from lifelike.detail import recover_detail
from lifelike.detail.maps import displacement_map, normal_map, side_by_side, wrinkle_picture
from lifelike.detail.refine import refine_mesh
from lifelike.testing.detail import ict_detail_scene
from lifelike.render.sh import directional_light
from lifelike.types import Lighting


@pytest.fixture(scope="module")
def ict_scene(ict_model):
    light = directional_light((0.5, -0.6, -0.62), colour=0.75, ambient=0.25)
    return ict_detail_scene(ict_model, ict_model.neutral, 800, light, np.random.default_rng(7))


def test_refine_writes_the_furrows_onto_the_users_vertices(ict_scene):
    s = ict_scene
    lighting = Lighting(coefficients=s.coefficients, albedo=s.albedo, skin_albedo=np.ones(3))
    refined, result = refine_mesh(s.image, s.mesh, lighting=lighting, masks=s.masks)
    assert np.array_equal(refined.triangles, s.mesh.triangles)
    dz = refined.vertices[:, 2] - s.mesh.vertices[:, 2]
    assert np.array_equal(refined.vertices[:, :2], s.mesh.vertices[:, :2])
    # truth at each vertex's pixel
    v = np.round(s.mesh.vertices[:, :2]).astype(int)
    inside = (v[:, 0] >= 0) & (v[:, 1] >= 0) & (v[:, 0] < 800) & (v[:, 1] < 800)
    truth = np.zeros(len(v))
    truth[inside] = s.dz[v[inside, 1], v[inside, 0]]
    moved = np.abs(dz) > 0
    assert moved.sum() > 20
    # each moved vertex carries the stage's displacement at its own pixel (bilinear)
    from scipy.ndimage import map_coordinates
    at_pixel = map_coordinates(result.displacement, [s.mesh.vertices[:, 1], s.mesh.vertices[:, 0]], order=1)
    assert np.allclose(dz[moved], at_pixel[moved])
    # and that displacement is the planted relief: moved vertices sink where the furrows are
    assert np.corrcoef(dz[moved], truth[moved])[0, 1] > 0.15  # measured 0.22: the stage's quality, not the write-back's
    assert np.median(dz[moved & (truth > 0.5 * truth.max())]) > 0
    # vertices off the furrows stay (almost all) where they were
    assert np.mean(np.abs(dz[truth == 0]) < 0.05) > 0.95
    assert result.n_wrinkles > 0


def test_maps_are_engine_ready(ict_scene):
    s = ict_scene
    lighting = Lighting(coefficients=s.coefficients, albedo=s.albedo, skin_albedo=np.ones(3))
    r = recover_detail(s.image, s.surface, lighting, s.masks)
    disp, scale = displacement_map(r, s.surface)
    assert disp.dtype == np.uint16 and disp.shape == s.surface.shape
    height = (disp.astype(float) - 32768) * scale
    furrow = r.displacement > 0.5 * r.displacement.max()
    assert np.all(height[furrow] < 0)  # furrows go inward along the normal
    assert np.all(disp[~s.surface.mask] == 32768)
    nmap = normal_map(r, s.surface)
    assert nmap.dtype == np.uint8 and nmap.shape == s.surface.shape + (3,)
    unchanged = s.surface.mask & (r.displacement == 0)
    unchanged &= np.roll(unchanged, 1, 0) & np.roll(unchanged, -1, 0) & np.roll(unchanged, 1, 1) & np.roll(unchanged, -1, 1)
    assert np.all(np.abs(nmap[unchanged].astype(int) - [128, 128, 255]) <= 1)
    assert np.any(np.abs(nmap[furrow].astype(int) - [128, 128, 255]).max(axis=1) > 5)
    pic = wrinkle_picture(s.image, r)
    assert pic.dtype == np.uint8 and pic.ndim == 3
    pair = side_by_side(r, s.surface, s.coefficients)
    assert pair.shape[1] % 2 == 0 and pair.dtype == np.uint8
    left, right = np.split(pair.astype(int), 2, axis=1)
    assert np.abs(left - right).max() > 10  # the detail shows under the same light
