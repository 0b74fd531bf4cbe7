"""One glasses detector: frames found on labelled photos that have them, not on those without;
tinted lenses told from clear; a frame drawn on a bare face is found at any roll and its mask lies
on it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lifelike.face.glasses import detect_glasses
from lifelike.face.landmarks import LEFT_EYE_CENTER, RIGHT_EYE_CENTER, detect_landmarks
from lifelike.io.images import load_photo, photo_from_array
from tests.shared_data import PHOTOS, shared

# labels.jsonl: clear 016 050 082, 029 (thin metal, three-quarter); sun 043 048, 075 (light frame, mirrored
# lenses); none 028 071 001 007, 093 (three-quarter, strong lashes: the rim cue alone fired on it), 003 (a camera
# held at the eye: the landmarks lie on it and a knuckle crease on the "nose")
CASES = {"016": "clear", "050": "clear", "082": "clear", "029": "clear", "043": "sun", "048": "sun", "075": "sun",
         "028": "none", "071": "none", "001": "none", "007": "none", "093": "none", "003": "none"}


@pytest.fixture(scope="module")
def found():
    out = {}
    for name in CASES:
        photo = load_photo(shared(PHOTOS / f"{name}.jpg"))
        out[name] = (photo, detect_glasses(photo.pixels, detect_landmarks(photo)))
    return out


def test_glasses_found_only_where_worn_and_tint_told(found):
    for name, label in CASES.items():
        g = found[name][1]
        assert g.present == (label != "none"), (name, g.cues)
        assert g.tinted == (label == "sun"), (name, g.cues)
        assert 0.5 <= g.confidence <= 1.0
        assert g.mask.any() == g.present
        assert set(g.summary()) == {"present", "tinted", "confidence"}


def test_mask_is_around_the_eyes(found):
    photo, g = found["050"]
    lm = detect_landmarks(photo)
    ys, xs = np.nonzero(g.mask)
    eyes = lm.points[[RIGHT_EYE_CENTER, LEFT_EYE_CENTER], :2]
    iod = float(np.linalg.norm(eyes[1] - eyes[0]))
    # The frame lies within about one interocular distance of the eyes' midpoint, above the mouth.
    mid = eyes.mean(axis=0)
    assert np.percentile(np.hypot(xs - mid[0], ys - mid[1]), 95) < 1.3 * iod
    assert g.mask.mean() < 0.1


def _draw_frame(pixels: np.ndarray, landmarks, bridge: bool = True) -> np.ndarray:
    """Black round rims around both eyes and a bridge between them, 4 % of the eye distance thick."""
    img = np.ascontiguousarray((pixels * 255).astype(np.uint8))
    eyes = landmarks.points[[RIGHT_EYE_CENTER, LEFT_EYE_CENTER], :2]
    iod = float(np.linalg.norm(eyes[1] - eyes[0]))
    angle = float(np.degrees(np.arctan2(*(eyes[1] - eyes[0])[::-1])))
    thick = max(2, int(0.04 * iod))
    for c in eyes:
        cv2.ellipse(img, tuple(int(v) for v in c), (int(0.42 * iod), int(0.33 * iod)), angle, 0, 360, (20, 20, 20), thick)
    inner = [eyes[0] + 0.42 * (eyes[1] - eyes[0]), eyes[1] - 0.42 * (eyes[1] - eyes[0])]
    if bridge:
        cv2.line(img, tuple(int(v) for v in inner[0]), tuple(int(v) for v in inner[1]), (20, 20, 20), thick)
    return img.astype(np.float32) / 255


def test_the_bridge_across_the_nose_decides(found):
    photo = found["028"][0]
    lm = detect_landmarks(photo)
    rims = detect_glasses(_draw_frame(photo.pixels, lm, bridge=False), lm)
    framed = detect_glasses(_draw_frame(photo.pixels, lm), lm)
    # Strong rims around both eyes without a bar across the nose are not a pair of glasses.
    assert rims.cues.ring > 0.16 and rims.cues.bridge < 0.06 and not rims.present, rims.cues
    assert framed.cues.bridge > 0.1 and framed.present, framed.cues


def test_a_frame_behind_an_object_over_the_cheek_is_not_taken(found):
    photo = found["028"][0]
    lm = detect_landmarks(photo)
    framed = _draw_frame(photo.pixels, lm)
    eyes = lm.points[[RIGHT_EYE_CENTER, LEFT_EYE_CENTER], :2]
    iod = float(np.linalg.norm(eyes[1] - eyes[0]))
    # A blue-grey object (a camera body) held over the right half of the face, below the eye.
    hidden = framed.copy()
    x, y = eyes[0]
    hidden[int(y + 0.2 * iod):int(y + 0.9 * iod), int(x - 0.6 * iod):int(x + 0.4 * iod)] = (0.30, 0.36, 0.42)
    seen, behind = detect_glasses(framed, lm), detect_glasses(hidden, lm)
    assert seen.present and max(seen.cues.not_skin) < 0.1, seen.cues
    assert behind.cues.not_skin[0] > 0.9 and not behind.present and behind.confidence < 0.6, behind.cues


@pytest.mark.parametrize("roll", [0.0, 25.0])
def test_a_drawn_frame_is_found_at_any_roll(found, roll):
    photo = found["028"][0]
    h, w = photo.height, photo.width
    rot = cv2.getRotationMatrix2D((w / 2, h / 2), roll, 1.0)
    turned = photo_from_array(cv2.warpAffine(photo.pixels, rot, (w, h), borderMode=cv2.BORDER_REFLECT))
    lm = detect_landmarks(turned)
    bare = detect_glasses(turned.pixels, lm)
    framed = _draw_frame(turned.pixels, lm)
    g = detect_glasses(framed, lm)
    assert not bare.present and g.present and not g.tinted, (bare.cues, g.cues)
    drawn = np.abs(framed - turned.pixels).max(axis=2) > 0.05
    # Most of the drawn frame is under the mask.
    assert (g.mask & drawn).sum() > 0.6 * drawn.sum()


def test_landmarks_picture_outlines_the_frame(found):
    from lifelike.face.coarse import coarse_mesh
    from lifelike.pictures import landmarks_picture

    for name, expect in (("050", True), ("028", False)):
        photo, g = found[name]
        lm = detect_landmarks(photo)
        img = landmarks_picture(photo.pixels, lm, coarse_mesh(lm), glasses=g)
        magenta = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] > 200)
        assert (magenta.sum() > 200) == expect, name
