"""Tracing (section 3.4.2, Eq. 3.5) and root labels (Eq. 3.6)."""

import numpy as np

from lifelike.hair.orientation import orientation_maps
from lifelike.testing.hair import draw_strands
from lifelike.hair.tracing import orient_from_landmark, rejoin_traces, trace_hairs


def _image(segments, size=160, width=1.2):
    polys = [np.array([p0, p1], float) for p0, p1 in segments]
    return draw_strands(np.full((size, size, 3), 0.8, np.float32), polys, [width] * len(polys), (0.2, 0.15, 0.1))[0]


def _trace(img):
    maps = orientation_maps(img, np.ones(img.shape[:2], bool), face_px=500)
    return trace_hairs(maps.hair, maps.orientation)


def test_one_straight_hair_is_one_trace_end_to_end():
    paths = _trace(_image([((30, 40), (130, 90))]))
    assert len(paths) == 1
    p = paths[0]
    ends = sorted([tuple(p[0]), tuple(p[-1])])
    assert np.linalg.norm(np.subtract(ends[0], (30, 40))) < 7  # the bank reaches ~lambda past a tip
    assert np.linalg.norm(np.subtract(ends[1], (130, 90))) < 7
    # Ordered: consecutive pixels are neighbours.
    assert np.all(np.abs(np.diff(p, axis=0)).max(axis=1) <= 1)


def test_crossing_hairs_are_rejoined_through_the_crossing():
    paths = _trace(_image([((20, 80), (140, 80)), ((80, 20), (80, 140))]))
    long = [p for p in paths if len(p) > 60]
    assert len(long) == 2
    for p in long:
        d = p[-1] - p[0]
        assert abs(d[0]) > 100 or abs(d[1]) > 100  # each goes all the way through


def test_sharp_turn_splits_the_trace():
    # A V: the two arms differ by 60 degrees at the apex (Eq. 3.5 cuts at > 10 degrees).
    paths = _trace(_image([((20, 30), (80, 130)), ((80, 130), (140, 30))]))
    long = [p for p in paths if len(p) > 40]
    assert len(long) == 2


def test_rejoin_needs_alignment_and_proximity():
    a = np.stack([np.arange(0, 20.0), np.zeros(20)], axis=1)
    b = np.stack([np.arange(22, 40.0), np.zeros(18)], axis=1)        # 2 px gap, aligned
    c = np.stack([np.full(15, 41.5), np.arange(1.0, 16.0)], axis=1)  # close to b's end, but at 90 deg
    out = rejoin_traces([a, b, c])
    assert len(out) == 2
    lengths = sorted(len(p) for p in out)
    assert lengths == [15, 38]
    far = np.stack([np.arange(30, 50.0), np.zeros(20)], axis=1)     # 11 px gap: stays apart
    assert len(rejoin_traces([a, far])) == 2


def test_root_is_endpoint_nearest_the_landmark():
    p = np.stack([np.arange(10.0), np.arange(10.0)], axis=1)
    out = orient_from_landmark([p, p], np.array([[20.0, 20.0], [-5.0, 0.0]]))
    np.testing.assert_allclose(out[0][0], [9, 9])
    np.testing.assert_allclose(out[1][0], [0, 0])
