"""Valley profiles along centre lines (lifelike.detail.profile): segments, shifts, flank lines."""

import numpy as np

from lifelike.testing import detail as syn
from lifelike.detail._shading import normals_from_gradients
from lifelike.detail._shading import shade_gradients as sh_shading
from lifelike.detail.profile import _composed_gains, fit_profiles, segment_ridges
from lifelike.render.sh import directional_light, sh_basis


def test_segments_cut_a_line_in_order_along_its_axis():
    ridges = np.full((60, 140), -1)
    ridges[30, 10:130] = 0  # 120 px, horizontal
    ridges[5:45, 5] = 1  # 40 px, vertical
    segs, owner, position, centres, normals = segment_ridges(ridges, 30.0)
    assert list(owner) == [0, 0, 0, 0, 1]
    row = segs[30, 10:130]
    assert np.all(np.diff(row) >= 0) or np.all(np.diff(row) <= 0)  # consecutive pieces along the line
    assert np.allclose(np.abs(normals[0]), [0, 1]) and np.allclose(np.abs(normals[1]), [1, 0])
    assert np.ptp(position[30, 10:130]) == 119 and np.allclose(np.sort(centres[:4]), [15, 45, 75, 105])


def _plane_scene(furrow, size=160, light=(0.45, -0.55, -0.7)):
    """A flat, uniformly coloured plane with one furrow under a directional light (no noise)."""
    mask = np.ones((size, size), bool)
    p0 = q0 = np.zeros((size, size))
    coef = directional_light(light, colour=0.75, ambient=0.25)
    albedo = np.full((size, size, 3), 0.7, np.float32)
    image, dz, labels = syn.render_detail_scene(p0, q0, mask, [furrow], albedo, coef, np.random.default_rng(0), noise=0.0)
    return image.astype(float), albedo.astype(float), p0, q0, coef, dz, mask


def test_a_line_on_the_flank_is_moved_onto_the_valley():
    x = np.arange(30, 130, 0.5)
    furrow = syn.Furrow("line", np.column_stack([x, np.full_like(x, 80.0)]), 4.0, 4.0)
    image, albedo, p0, q0, coef, dz, mask = _plane_scene(furrow)
    ridges = np.full(mask.shape, -1)
    ridges[84, 40:120] = 0  # detected one width off the true centre (row 80)
    truth = dz[80, 60:100].mean()
    kw = dict(widths=(2.0, 3.0, 4.0, 6.0))
    fixed = fit_profiles(image, albedo, p0, q0, coef, ridges, mask, shifts=(), **kw)
    moved = fit_profiles(image, albedo, p0, q0, coef, ridges, mask, **kw)
    assert abs(np.flatnonzero(moved.centre[:, 80] == 0)[0] - 80) <= 1
    # measured: 17 % shallow once moved (the width ladder picks 6 px on the flank), 54 % in place
    assert abs(moved.dz[80, 60:100].mean() - truth) / truth < 0.25
    assert abs(fixed.dz[80, 60:100].mean() - truth) / truth > 0.4
    assert moved.gains[0] > 1.5 * fixed.gains[0]


def test_the_relief_as_drawn_is_scored_where_it_lies():
    """``_composed_gains``: the true relief lowers its pixels' energy by all of it (the rendered
    furrow is the only residual); the same relief drawn two widths off the furrow raises it."""
    x = np.arange(30, 130, 0.5)
    furrow = syn.Furrow("line", np.column_stack([x, np.full_like(x, 80.0)]), 3.0, 4.0)
    image, albedo, p0, q0, coef, dz, mask = _plane_scene(furrow)
    owner = np.where((np.abs(np.arange(160) - 80) <= 12)[:, None] & mask, 0, -1)
    shade = np.ones(mask.shape)
    e0 = np.sum((image - albedo * sh_shading(p0, q0, coef)) ** 2, axis=2)[owner == 0].sum()
    right = _composed_gains(image, albedo, p0, q0, coef, dz, shade, owner, 1)
    off = _composed_gains(image, albedo, p0, q0, coef, np.roll(dz, 8, axis=0), shade, owner, 1)
    assert right[0] > 0.95 * e0
    assert off[0] < 0
