"""Glasses never become relief: the detail stage leaves the coarse surface under the frames that
:func:`lifelike.face.glasses.detect_glasses` finds, and under the ring where frames run."""

import numpy as np
import pytest
from scipy import ndimage as ndi

from lifelike.detail import recover_detail
from lifelike.detail.detect import frame_lines, frame_ring, occluders, px_per_mm
from lifelike.face.coarse import pixel_surface
from lifelike.face.glasses import detect_glasses
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.io.images import load_photo
from lifelike.lighting import fit_lighting
from lifelike.types import FaceMasks
from shared_data import PHOTOS, shared


def _scene(path):
    photo = load_photo(path)
    shape = (photo.height, photo.width)
    landmarks = detect_landmarks(photo)
    masks = face_masks(landmarks, shape)
    return photo, landmarks, masks, pixel_surface(landmarks, masks, shape)


@pytest.mark.parametrize("name", ["050", "038"])  # clear frames with a beard; sunglasses (tinted)
def test_frames_never_become_relief(name):
    photo, landmarks, masks, surface = _scene(shared(PHOTOS / f"{name}.jpg"))
    glasses = detect_glasses(photo.pixels, landmarks)
    assert glasses.present
    frames = occluders(glasses.mask, masks)
    assert frames.sum() > 0.02 * masks.face.sum()
    lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
    for method in ("residual", "intrinsic"):
        r = recover_detail(photo.pixels, surface, lighting, masks, method=method, glasses_mask=glasses.mask)
        assert np.all(r.displacement[frames] == 0.0)
        near = ndi.binary_dilation(frames, iterations=max(int(px_per_mm(masks)), 1))
        for w in r.wrinkles:  # no valley runs along a frame's edge
            assert near[w.pixels[:, 1], w.pixels[:, 0]].mean() < 0.5


def test_the_frame_ring_is_occluded_only_where_glasses_are_found(photo_paths):
    for name, worn in (("050", True), ("028", False)):
        photo, landmarks, masks, _ = _scene(photo_paths[name])
        ring = frame_ring(masks)
        covered = (occluders(detect_glasses(photo.pixels, landmarks).mask, masks) & ring).sum() / ring.sum()
        assert (covered == 1.0) if worn else (covered == 0.0), (name, covered)


def test_large_lower_rims_never_become_valleys():
    """034's frames are large: their lower rims run up to 35 mm below the lids, past the rims the
    detector traces; no valley may follow them (a zone wider than the stage's own, so it can fail)."""
    photo, landmarks, masks, surface = _scene(shared(PHOTOS / "034.jpg"))
    glasses = detect_glasses(photo.pixels, landmarks)
    assert glasses.present
    lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
    r = recover_detail(photo.pixels, surface, lighting, masks, glasses_mask=glasses.mask)
    near = frame_ring(masks, outer_mm=30.0, rise_mm=15.0, drop_mm=25.0)
    lab, n = ndi.label(masks.eyes)
    eye_w = np.median([sl[1].stop - sl[1].start for sl in ndi.find_objects(lab)])
    along = [w for w in r.wrinkles if near[w.pixels[:, 1], w.pixels[:, 0]].mean() >= 0.6
             and np.hypot(*np.ptp(w.pixels, axis=0)) >= 0.5 * eye_w]
    assert not along, [w.centroid for w in along]
    assert r.n_wrinkles > 0  # the rest of the face keeps its wrinkles


def test_frame_lines_follow_the_frame_the_mask_touches_and_nothing_else():
    """A thin dark rim joined to a stub of detected frame is traced all round; a thin line that
    does not touch the frame, and a wide soft shading valley across the rim's path, are not."""
    h = w = 300
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    face = np.hypot(xx - 150, yy - 150) < 140  # 280 px wide: 2 px per mm
    eyes = np.hypot((xx - 150) / 12, (yy - 120) / 5) < 1
    empty = np.zeros((h, w), bool)
    masks = FaceMasks(face=face, eyes=eyes, mouth=empty, brows=empty, lips=empty)
    lum = np.full((h, w), 0.6)
    lum *= 1 - 0.25 * np.exp(-0.5 * ((yy - 200) / 8.0) ** 2)  # a wide shading valley, 16 mm tall
    rim = np.abs(np.hypot(xx - 150, yy - 130) - 50) < 1.5  # a 1.5 mm rim around the eye
    stray = (np.abs(yy - 40) < 1.0) & (np.abs(xx - 150) < 40)  # a thin line off the frame
    lum[rim | stray] = 0.25
    frames = rim & (yy < 90)  # the detector found the rim's top only
    traced = frame_lines(np.repeat(lum[..., None], 3, axis=2), frames, masks)
    assert traced[rim].mean() == 1.0
    assert not traced[stray].any()
    valley = (np.abs(yy - 200) < 3) & (np.abs(xx - 150) > 70)  # the valley's floor away from the rim
    assert not traced[valley].any()
    assert not frame_lines(np.repeat(lum[..., None], 3, axis=2), empty, masks).any()


def test_round_rims_the_detector_misses_are_occluded():
    """029's large round lenses: the detector's rim paths run around the eyes, well inside the real
    rims, and a valley followed the right lens's inner rim down the nose (columns 420-445, rows
    435-480) while only the mask and the ring were occluded; the frame lines traced from the mask
    cover that rim (the stage leaves every occluded pixel as it was: ``test_frames_never_become_relief``)."""
    photo = load_photo(shared(PHOTOS / "029.jpg"))
    landmarks = detect_landmarks(photo)
    masks = face_masks(landmarks, (photo.height, photo.width))
    glasses = detect_glasses(photo.pixels, landmarks)
    assert glasses.present
    rim = (slice(435, 480), slice(420, 445))
    assert occluders(glasses.mask, masks)[rim].mean() < 0.3
    assert occluders(glasses.mask, masks, photo.pixels)[rim].mean() > 0.6  # 0.13 -> 0.72
