"""The glasses' left-overs: the eyes seen through clear lenses kept, the frame's marks beside the mask taken."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np


def _landmarks(points_xy: dict, face_size: float):
    points = np.zeros((478, 3))
    for i, xy in points_xy.items():
        points[i, :2] = xy
    return SimpleNamespace(points=points, face_size=face_size)


def test_the_eye_guard_reaches_the_upper_lashes_and_only_the_lower_lid_margin():
    """The upper lashes are the longer: the guard reaches 1.2 % of the face size above the eye's
    corner line and 0.4 % below it, for each eye on its own side of the face."""
    from lifelike.head.leftovers import eye_guard

    h, w = 200, 400
    eyes = np.zeros((h, w), bool)
    eyes[95:105, 80:140] = True
    eyes[95:105, 260:320] = True
    landmarks = _landmarks({33: (80, 100), 133: (140, 100), 263: (320, 100), 362: (260, 100),
                            10: (200, 0), 152: (200, 199)}, face_size=500.0)  # 1.2 % = 6 px, 0.4 % = 2 px
    guard = eye_guard(SimpleNamespace(eyes=eyes), landmarks)
    for x in (110, 290):
        column = np.flatnonzero(guard[:, x])
        assert column.min() == 95 - 6 and column.max() == 104 + 2, (x, column.min(), column.max())
    assert not guard[:, 150:250].any()


def test_leftover_marks_touching_the_mask_join_it_shading_and_far_marks_do_not():
    """Skin lit from above (lightness 60 at the top to 80 at the bottom, a fine grain) with a hole:
    a dark rim piece and a light glare touching the hole join it; a dark spot as strong but
    beyond the reach, the shading itself and a dark piece where it is not allowed (an eye) do not."""
    from lifelike.head.leftovers import leftover_patches

    rng = np.random.default_rng(0)
    h, w = 240, 240
    yy, xx = np.mgrid[0:h, 0:w]
    lightness = (60 + 20 * yy / h + rng.normal(0, 1.0, (h, w))).astype(np.float32)
    hole = (np.abs(yy - 120) < 20) & (np.abs(xx - 120) < 40)
    rim = (yy >= 140) & (yy < 143) & (np.abs(xx - 120) < 30)  # just below the hole, touching it
    glare = (yy >= 91) & (yy < 101) & (xx >= 140) & (xx < 150)  # above it, touching it
    far = (yy >= 200) & (yy < 203) & (np.abs(xx - 120) < 30)  # 60 px below: beyond 2 % of 500 px
    eye = (yy >= 140) & (yy < 143) & (xx >= 60) & (xx < 75)  # touching the hole, not allowed
    lightness[rim | far] -= 30
    lightness[eye] -= 30
    lightness[glare] += 25
    allowed = ~eye
    skin = ~hole & ~rim & ~glare & ~far & ~eye
    found = leftover_patches(lightness, hole, skin, allowed, face=500.0)
    assert found[rim].mean() > 0.95 and found[glare].mean() > 0.95
    assert not found[far].any() and not found[eye].any() and not found[hole].any()
    assert found[~(rim | glare)].mean() < 0.002  # the shading and the grain stay
    again = leftover_patches(lightness, hole, skin, allowed, face=500.0)
    assert np.array_equal(found, again)


def test_a_light_band_in_the_brows_joins_the_mask_the_brows_dark_hairs_do_not():
    """Inside the brows' mask only a mark lighter than the skin joins (a clear frame's top edge
    under the brow); the brow's own dark hairs touching the hole stay."""
    from lifelike.head.leftovers import leftover_patches

    rng = np.random.default_rng(1)
    h, w = 240, 240
    yy, xx = np.mgrid[0:h, 0:w]
    lightness = (70 + rng.normal(0, 1.5, (h, w))).astype(np.float32)
    hole = (np.abs(yy - 120) < 20) & (np.abs(xx - 120) < 40)
    brows = (yy >= 88) & (yy < 101) & (np.abs(xx - 120) < 45)  # down to the hole (from row 101)
    edge = brows & (yy >= 96) & (xx < 120)  # a light band along the hole's top, left half
    hairs = brows & (yy >= 92) & (xx >= 125)  # the brow's dark hairs, right half, down to the hole
    lightness[edge] += 14  # above the 8 L floor
    lightness[hairs] -= 30
    allowed = ~brows
    skin = ~hole & ~brows
    found = leftover_patches(lightness, hole, skin, allowed, face=500.0, light_only=brows)
    assert found[edge].mean() > 0.9
    assert not found[hairs].any()
    without = leftover_patches(lightness, hole, skin, allowed, face=500.0)
    assert not without[brows].any()
