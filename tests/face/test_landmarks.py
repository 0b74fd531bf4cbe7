"""Landmarks land on the right features of real photos and of ICT renders with known points."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import skimage.data

from lifelike.errors import NoFaceError, UsageError
from lifelike.face.landmarks import IBUG68, LEFT_EYE_CENTER, NOSE_TIP, RIGHT_EYE_CENTER, detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.io.images import load_photo, photo_from_array


@pytest.fixture(scope="module")
def detected(photo_paths):
    out = {}
    for name, path in photo_paths.items():
        photo = load_photo(path)
        out[name] = (photo, detect_landmarks(photo))
    return out


def test_478_points_in_full_resolution_pixels(detected):
    for name, (photo, lm) in detected.items():
        assert lm.points.shape == (478, 3)
        assert lm.confidence > 0.5, name
        # A 1000x1000 crop of a face: the face spans a good part of the photo, not 192 px.
        assert 300 < lm.face_size < 1500, (name, lm.face_size)
        assert (lm.box[:2] >= -1).all() and (lm.box[2:] <= [photo.width, photo.height]).all()


def test_iris_inside_eye_region_and_nose_below_eyes(detected):
    for name, (photo, lm) in detected.items():
        masks = face_masks(lm, (photo.height, photo.width))
        for centre in (RIGHT_EYE_CENTER, LEFT_EYE_CENTER):
            x, y = np.round(lm.points[centre, :2]).astype(int)
            assert masks.eyes[y, x], (name, centre)
        # Every iris point near its eye: a squinting eye hides part of the iris under the lids.
        near = int(0.02 * lm.face_size)
        for k in range(468, 478):
            x, y = np.round(lm.points[k, :2]).astype(int)
            assert masks.eyes[max(y - near, 0):y + near + 1, max(x - near, 0):x + near + 1].any(), (name, k)
        right, left, nose = lm.points[RIGHT_EYE_CENTER], lm.points[LEFT_EYE_CENTER], lm.points[NOSE_TIP]
        assert right[0] < nose[0] < left[0], name  # subject's right eye on the image's left
        assert nose[1] > max(right[1], left[1]) + 0.05 * lm.face_size, name
        assert nose[2] < right[2] and nose[2] < left[2], name  # the nose is closer to the camera


def test_ibug68_order_follows_the_face(detected):
    for name, (_, lm) in detected.items():
        p = lm.points[IBUG68]
        assert np.argmax(p[:17, 1]) in (7, 8, 9), name  # the chin is the lowest jaw point
        assert p[0, 0] < p[8, 0] < p[16, 0]
        assert p[36, 0] < p[39, 0] < p[42, 0] < p[45, 0]  # eye corners left to right in the image
        assert p[48, 0] < p[54, 0] and p[51, 1] < p[57, 1]  # mouth corners, upper above lower lip
        assert p[27, 1] < p[30, 1]  # nose bridge runs down


def test_ibug68_matches_ict_landmarks_on_renders(ict_model):
    from lifelike.render.sh import directional_light
    from lifelike.testing.faces import render_face, sample_identity, skin_albedo, to_image_space
    from lifelike.types import Mesh

    rng = np.random.default_rng(7)
    errors = []
    for _ in range(2):
        vertices, _ = to_image_space(sample_identity(ict_model, rng), 640, 640,
                                     reference=np.arange(ict_model.face_vertices))
        render = render_face(Mesh(vertices, ict_model.triangles), 640, 640,
                             directional_light((0.2, -0.3, -1.0), ambient=0.3), skin_albedo(640, 640, rng))
        lm = detect_landmarks(photo_from_array(render.image))
        truth = vertices[ict_model.landmarks68]
        size = np.linalg.norm(np.ptp(truth, axis=0))
        per_point = np.linalg.norm(lm.points[IBUG68, :2] - truth[:, :2], axis=1) / size
        errors.append(per_point)
    errors = np.concatenate(errors)
    # Inner points (brows, eyes, nose, mouth: 17..67) are well defined; the jaw contour is a
    # silhouette in both models and may slide along it.
    inner = np.concatenate([np.arange(17, 68), np.arange(17, 68) + 68])
    assert np.median(errors[inner]) < 0.035, np.median(errors[inner])
    assert np.median(errors) < 0.05


def test_no_face_is_a_clear_error():
    with pytest.raises(NoFaceError, match="no face"):
        detect_landmarks(photo_from_array(skimage.data.coffee()))
    flat = np.full((400, 400, 3), 0.5, np.float32)
    with pytest.raises(NoFaceError):
        detect_landmarks(photo_from_array(flat))


def test_two_faces_take_the_largest_with_a_warning(photo_paths, caplog):
    import cv2

    big = load_photo(photo_paths["028"]).pixels
    small = cv2.resize(load_photo(photo_paths["071"]).pixels, (600, 600), interpolation=cv2.INTER_AREA)
    canvas = np.full((1000, 1700, 3), 0.5, np.float32)
    canvas[:, :1000] = big
    canvas[200:800, 1080:1680] = small
    photo = photo_from_array(canvas)
    with caplog.at_level(logging.WARNING, logger="lifelike"):
        first = detect_landmarks(photo)
    assert first.n_faces == 2 and "2 faces" in caplog.text
    assert first.points[:, 0].mean() < 1000  # the old man, the larger face
    second = detect_landmarks(photo, face=1)
    assert second.points[:, 0].mean() > 1080
    assert second.face_size < first.face_size
    with pytest.raises(UsageError, match="only 2 were found") as caught:
        detect_landmarks(photo, face=2)
    assert caught.value.parameters == ("face",)  # the CLI writes it as its flag
    assert "--face=2 asked for" in caught.value.message_for({"face": "--face"})


def test_small_face_in_a_large_photo_is_found(photo_paths):
    import cv2

    face = cv2.resize(load_photo(photo_paths["050"]).pixels, (260, 260), interpolation=cv2.INTER_AREA)
    canvas = np.full((2400, 3200, 3), 0.45, np.float32)
    canvas[1500:1760, 2500:2760] = face
    lm = detect_landmarks(photo_from_array(canvas))
    assert 2500 < lm.points[:, 0].mean() < 2760 and 1500 < lm.points[:, 1].mean() < 1760


def test_face_cut_by_the_border_is_refused(photo_paths):
    pixels = load_photo(photo_paths["028"]).pixels
    cut = np.ascontiguousarray(pixels[:, 520:])  # the right half of the face only
    with pytest.raises(NoFaceError):
        detect_landmarks(photo_from_array(cut))
