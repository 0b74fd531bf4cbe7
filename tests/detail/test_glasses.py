"""Glasses frames are found on the shared photos that have them (050, 016) and not on the others."""

import pytest

from lifelike.detail.detect import allowed_region, glasses_mask
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.io.images import load_photo


@pytest.fixture(scope="module")
def glasses_fraction(photo_paths):
    out = {}
    for name in ("050", "016", "028", "071"):
        photo = load_photo(photo_paths[name])
        masks = face_masks(detect_landmarks(photo), (photo.height, photo.width))
        frames = glasses_mask(photo.pixels.mean(axis=2), masks)
        out[name] = frames.sum() / masks.face.sum()
        assert not (allowed_region(masks, glasses=frames) & frames).any()
    return out


def test_frames_found_only_where_there_are_glasses(glasses_fraction):
    # measured: 050 7.6 %, 016 4.4 % of the face; 028 0.5 %, 071 1.3 % (eyelid creases)
    with_glasses = min(glasses_fraction["050"], glasses_fraction["016"])
    without = max(glasses_fraction["028"], glasses_fraction["071"])
    assert with_glasses > 0.03
    assert with_glasses > 3 * without


@pytest.mark.parametrize("name", ["050", "038"])  # clear frames with a beard; sunglasses (tinted)
def test_frames_never_become_relief(name):
    """The detail stage asks :func:`occluders` for the frames and leaves the coarse surface there."""
    import numpy as np
    from scipy import ndimage as ndi

    from lifelike.detail import recover_detail
    from lifelike.detail.detect import occluders, px_per_mm
    from lifelike.face.coarse import pixel_surface
    from lifelike.lighting import fit_lighting
    from shared_data import PHOTOS, shared

    photo = load_photo(shared(PHOTOS / f"{name}.jpg"))
    shape = (photo.height, photo.width)
    masks = face_masks(detect_landmarks(photo), shape)
    surface = pixel_surface(detect_landmarks(photo), masks, shape)
    lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
    frames = occluders(photo.pixels, masks)
    assert frames.sum() > 0.02 * masks.face.sum()
    for method in ("residual", "intrinsic"):
        r = recover_detail(photo.pixels, surface, lighting, masks, method=method)
        assert np.all(r.displacement[frames] == 0.0)
        near = ndi.binary_dilation(frames, iterations=max(int(px_per_mm(masks)), 1))
        for w in r.wrinkles:  # no valley runs along a frame's edge
            assert near[w.pixels[:, 1], w.pixels[:, 0]].mean() < 0.5


def test_the_frame_ring_is_occluded_only_when_frames_are_found(photo_paths):
    from lifelike.detail.detect import frame_ring, occluders

    for name, glasses in (("050", True), ("028", False)):
        photo = load_photo(photo_paths[name])
        masks = face_masks(detect_landmarks(photo), (photo.height, photo.width))
        ring = frame_ring(masks)
        covered = (occluders(photo.pixels, masks) & ring).sum() / ring.sum()
        assert (covered == 1.0) if glasses else (covered < 0.1), (name, covered)
