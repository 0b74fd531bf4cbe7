"""Tracking through a clip: small faces found by the photo path's detector, followed frame to frame
(region, optical flow), the face chosen once and kept by position and size."""

import numpy as np
import pytest
from shared_data import PHOTOS, shared

from lifelike.errors import UsageError


@pytest.fixture(scope="module")
def group():
    """A 24-frame hand-held group shot of four shared portraits with faces ~50 px wide."""
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.io.images import load_photo
    from lifelike.testing.video import group_clip

    portraits = []
    for name in ("001.jpg", "016.jpg", "029.jpg", "044.jpg"):
        photo = load_photo(shared(PHOTOS / name))
        portraits.append(((photo.pixels * 255 + 0.5).astype(np.uint8), detect_landmarks(photo).box))
    return group_clip(portraits, np.random.default_rng(1), frames=24)


def _centres(tracks):
    return np.nanmean(tracks.points[:, :468, :2], axis=1)


def test_small_faces_are_found_and_followed(group):
    from lifelike.video.tracking import REGION, track_landmarks

    tracks = track_landmarks(group)
    widths = np.ptp(tracks.points[:, :468, 0], axis=1)
    assert tracks.tracked.mean() >= 0.9 and 40 <= np.nanmedian(widths) <= 75
    assert (tracks.source == REGION).sum() >= 20  # followed, not searched anew in every frame
    assert tracks.segment.max() == 0
    # the camera pans <= ~4 px a frame: the followed face never jumps to a neighbour (>= 60 px away)
    assert np.nanmax(np.linalg.norm(np.diff(_centres(tracks), axis=0), axis=1)) < 12


def test_the_face_is_chosen_once_by_size(group):
    from lifelike.face.landmarks import FaceFinder
    from lifelike.video.tracking import track_landmarks

    with FaceFinder() as finder:
        faces = sorted(finder.find(group.pixels[0], every=True), key=lambda p: -np.ptp(p[:, 0]) * np.ptp(p[:, 1]))
    assert len(faces) == 4
    chosen = [track_landmarks(group, face=k) for k in (0, 3)]
    for k, tracks in zip((0, 3), chosen):
        assert tracks.tracked.mean() >= 0.9
        np.testing.assert_allclose(_centres(tracks)[0], faces[k][:468, :2].mean(axis=0), atol=2.0)
        assert np.nanmax(np.linalg.norm(np.diff(_centres(tracks), axis=0), axis=1)) < 12
    with pytest.raises(UsageError, match=r": face 4 asked for, but the first frame with faces .* shows 4 \(0..3\)") as err:
        track_landmarks(group, face=4)
    assert err.value.parameters == ("face",)
    with pytest.raises(UsageError, match="^face must be 0 or more"):
        track_landmarks(group, face=-1)


def test_optical_flow_carries_the_face_where_the_detector_misses(group, monkeypatch):
    """Frames 10-12 hidden from the detector: flow moves the landmarks there, within a few pixels
    of what the detector reports when it can see them."""
    from lifelike.face.landmarks import FaceFinder
    from lifelike.video.tracking import FLOW, track_landmarks

    seen = track_landmarks(group)
    hidden = group.pixels[10:13]

    def blind(method):
        def wrapped(self, image, *args, **kwargs):
            return [] if np.shares_memory(image, hidden) else method(self, image, *args, **kwargs)
        return wrapped

    monkeypatch.setattr(FaceFinder, "in_region", blind(FaceFinder.in_region))
    monkeypatch.setattr(FaceFinder, "find", blind(FaceFinder.find))
    tracks = track_landmarks(group)
    assert list(tracks.source[10:13]) == [FLOW] * 3 and tracks.tracked[10:13].all()
    error = np.linalg.norm(tracks.points[10:13, :468, :2] - seen.points[10:13, :468, :2], axis=2)
    assert np.median(error) < 2.0  # face ~55 px wide
    assert tracks.source[13] != FLOW  # the detector takes over again


def test_a_face_found_after_skipped_searches_is_followed_back(group, monkeypatch):
    """Frames 0-6 hidden from the detector: with every third frame searched the face is found at
    frame 9 and followed back through 8 and 7, the frames a search of every frame finds."""
    from lifelike.face.landmarks import FaceFinder
    from lifelike.video.tracking import DETECTED, REGION, track_landmarks

    hidden, searches = group.pixels[:7], []

    def blind(method, counted):
        def wrapped(self, image, *args, **kwargs):
            if counted:
                searches.append(1)
            return [] if np.shares_memory(image, hidden) else method(self, image, *args, **kwargs)
        return wrapped

    monkeypatch.setattr(FaceFinder, "in_region", blind(FaceFinder.in_region, False))
    monkeypatch.setattr(FaceFinder, "find", blind(FaceFinder.find, True))
    every = track_landmarks(group, search_stride=1)
    searched_every = len(searches)
    strided = track_landmarks(group, search_stride=3)
    assert not every.tracked[:7].any() and every.tracked[7:].all()
    np.testing.assert_array_equal(strided.tracked, every.tracked)
    assert list(strided.source[7:10]) == [REGION, REGION, DETECTED] and every.source[7] == DETECTED
    # the same face (~50 px wide, neighbours >= 60 px away); a crop's landmarks and a search's
    # differ by a few pixels on a face this small
    centres = [np.mean(t.points[7:, :468, :2], axis=1) for t in (strided, every)]
    np.testing.assert_allclose(centres[0], centres[1], atol=8.0)
    assert len(searches) - searched_every == 4 < searched_every  # frames 0, 3, 6, 9 against 0..7
