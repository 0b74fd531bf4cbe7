"""The forehead pass: a furrow above the oval is found with the forehead's own line statistics, the
oval below the forehead keeps the oval pass's result bit for bit, and smooth skin gets nothing."""

import numpy as np
import pytest
from scipy import ndimage as ndi

from lifelike.detail import detect, recover_detail
from lifelike.detail.forehead import forehead_zone, recover_forehead
from lifelike.types import FaceMasks, PixelSurface


def _split(scene):
    """The sphere's lower part as the 'oval', its top (the planted forehead furrow, at 0.25 of the
    height above the centre) beyond it; a brow band at 0.12 of the height above the centre."""
    surface, masks = scene["surface"], scene["masks"]
    h, w = surface.shape
    rows = np.indices((h, w))[0]
    inside = surface.mask & (rows > 0.5 * h - 0.16 * h)
    oval = PixelSurface(depth=np.where(inside, surface.depth, np.nan),
                        normals=np.where(inside[..., None], surface.normals, 0.0), mask=inside)
    brows = inside & (np.abs(rows - (0.5 * h - 0.13 * h)) < 2)
    # the oval holds the sphere's widest row: the scale (px per mm) is the whole sphere's
    oval_masks = FaceMasks(face=inside, eyes=masks.eyes, mouth=masks.mouth, brows=brows, lips=masks.lips)
    return oval, oval_masks


@pytest.fixture(scope="module")
def passes(furrow_scene):
    s = furrow_scene
    oval, masks = _split(s)
    first = recover_detail(s["image"], oval, s["lighting"], masks)
    merged = recover_forehead(s["image"], oval, first, s["surface"], s["lighting"], masks)
    return first, merged, forehead_zone(masks)


def test_forehead_furrow_beyond_the_oval_is_found(furrow_scene, passes):
    first, merged, zone = passes
    labels = furrow_scene["labels"]
    forehead = [k for k, f in enumerate(furrow_scene["furrows"]) if f.name == "forehead"][0]
    assert not any(np.mean(labels[w.pixels[:, 1], w.pixels[:, 0]] == forehead) > 0.5 for w in first.wrinkles)
    hits = [np.mean(labels[w.pixels[:, 1], w.pixels[:, 0]] == forehead) for w in merged.wrinkles]
    assert max(hits) > 0.5
    line = labels == forehead
    assert np.median(merged.displacement[line]) > 0.3 * np.median(furrow_scene["dz"][line])  # a valley, deep


def test_below_the_forehead_the_oval_pass_is_kept_bit_for_bit(furrow_scene, passes):
    first, merged, zone = passes
    below = ~zone
    oval = _split(furrow_scene)[0].mask
    assert np.array_equal(merged.displacement[below], first.displacement[below])
    assert np.array_equal(merged.normals[below & oval], first.normals[below & oval])
    assert np.array_equal(merged.wrinkle_mask[below], first.wrinkle_mask[below])
    assert np.array_equal(merged.albedo[below & oval], first.albedo[below & oval])
    assert all(a is b for a, b in zip(merged.wrinkles, first.wrinkles))
    assert merged.energy_wrinkle < merged.energy_wrinkle_coarse


def test_smooth_forehead_gets_no_relief(flat_scene):
    s = flat_scene
    oval, masks = _split(s)
    first = recover_detail(s["image"], oval, s["lighting"], masks)
    merged = recover_forehead(s["image"], oval, first, s["surface"], s["lighting"], masks)
    assert merged.n_wrinkles == first.n_wrinkles == 0
    assert not merged.displacement.any()
    new = s["surface"].mask & ~oval.mask
    assert np.isfinite(merged.depth[new]).all() and np.allclose(merged.normals[new], s["surface"].normals[new], atol=1e-9)


@pytest.mark.parametrize("where", [(0.12, -0.3), (-0.15, -0.2)])
def test_a_mole_on_the_forehead_is_albedo(flat_scene, where):
    """A dark compact spot 3 mm across above the brows: found as a mole, no valley drawn near it,
    and the forehead's albedo keeps it (the pass ran on the photo with it filled in)."""
    s = flat_scene
    h, w = s["surface"].shape
    rows, cols = np.indices((h, w))
    cx, cy = w / 2 + where[0] * w, h / 2 + where[1] * h
    mole = (cols - cx) ** 2 + (rows - cy) ** 2 < (1.5 * s["mm"]) ** 2
    image = np.where(mole[..., None], 0.45 * s["image"], s["image"])
    assert detect.mole_mask(image, s["surface"].mask, s["mm"])[mole].all()
    oval, masks = _split(s)
    first = recover_detail(image, oval, s["lighting"], masks)
    merged = recover_forehead(image, oval, first, s["surface"], s["lighting"], masks)
    near = np.hypot(cols - cx, rows - cy) < 4 * s["mm"]
    assert merged.displacement[near].max() < 0.05 * s["mm"]
    ring = near & ~ndi.binary_dilation(mole, iterations=int(2 * s["mm"]))
    assert np.median(merged.albedo[mole].mean(axis=1)) < 0.6 * np.median(merged.albedo[ring].mean(axis=1))


def test_no_mole_along_a_furrow(furrow_scene):
    """The skin texture's dark spots may be moles; a furrow's valley never is (it is long)."""
    s = furrow_scene
    assert not detect.mole_mask(s["image"], s["surface"].mask, s["mm"])[s["labels"] >= 0].any()
