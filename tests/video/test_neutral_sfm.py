"""Neutral-frame selection and rest shape on synthetic ICT-FaceKit tracks with known answers."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lifelike.video.neutral import select_neutral
from lifelike.video.procrustes import procrustes_error
from lifelike.video.sfm import reconstruct_rest_shape
from lifelike.testing.video import synthetic_sequence
from lifelike.video.tracking import Tracks


def _run(seq):
    sel = select_neutral(Tracks.from_points(seq.landmarks), seq.template_landmarks)
    keep = np.flatnonzero(sel.neutral)
    ref = int(np.flatnonzero(keep == sel.reference)[0])
    rest = reconstruct_rest_shape(seq.dense[keep], seq.landmarks[keep], seq.template_landmarks, ref)
    return sel, rest


@pytest.mark.parametrize("seed", [11, 12])
def test_overreacted_frames_rejected_and_rest_shape_recovered(ict_model, seed):
    seq = synthetic_sequence(ict_model, np.random.default_rng(seed), frames=40, points=4000)
    sel, rest = _run(seq)
    caught = (sel.overreacted & seq.overreacted).sum() / seq.overreacted.sum()
    assert caught >= 0.9
    assert (sel.overreacted & ~seq.overreacted).sum() <= 2
    assert not seq.overreacted[sel.reference]
    # Similarity Procrustes error of the rest shape, in % of the face size (target <= 2%).
    assert procrustes_error(rest.points, seq.truth) < 0.005
    # The depth sign is right without any reflection allowed: the nose tip (iBUG 30) is closer to
    # the camera (smaller z) than the ends of the jaw contour (iBUG 0 and 16, by the ears).
    assert rest.landmarks[30, 2] < rest.landmarks[[0, 16], 2].mean() - 2.0


def test_without_rejection_the_rest_shape_is_worse(ict_model):
    seq = synthetic_sequence(ict_model, np.random.default_rng(13), frames=40, points=4000, overreacted=0.3,
                             strong=(0.9, 1.0))
    sel, rest = _run(seq)
    all_frames = reconstruct_rest_shape(seq.dense, seq.landmarks, seq.template_landmarks, sel.reference)
    assert procrustes_error(rest.points, seq.truth) < procrustes_error(all_frames.points, seq.truth)


def test_rotation_only_sequence(ict_model):
    # Pure head rotation about the vertical axis, no expression: nothing to reject, exact shape.
    yaw = np.radians(np.linspace(-35, 35, 30))
    rots = Rotation.from_euler("y", yaw[:, None]).as_matrix()
    seq = synthetic_sequence(ict_model, np.random.default_rng(14), frames=30, points=3000, overreacted=0.0,
                             mild=0.0, rotations=rots, missing=0.05)
    sel, rest = _run(seq)
    assert sel.overreacted.sum() <= 1
    assert procrustes_error(rest.points, seq.truth) < 0.005


def test_lost_frames_are_skipped():
    rng = np.random.default_rng(2)
    base = rng.normal(size=(68, 3)) * [50, 60, 20]
    rots = Rotation.from_euler("y", np.linspace(-20, 20, 12)[:, None], degrees=True).as_matrix()
    pts = np.einsum("fij,nj->fni", rots[:, :2], base) + 300
    pts[[3, 7]] = np.nan
    tracks = Tracks.from_points(pts)
    sel = select_neutral(tracks, base)
    assert not sel.neutral[[3, 7]].any() and np.isnan(sel.errors[[3, 7]]).all()
    assert sel.neutral.sum() == 10
