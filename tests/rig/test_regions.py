import numpy as np
import pytest
import scipy.sparse as sp

from lifelike.rig.geometry import vertex_adjacency
from lifelike.rig.regions import (SUPER_TRIANGLES, _CANONICAL_68, classify_vertices, face_frame, inside_outside,
                                  knn_repair, region_points)


def test_inside_outside_eq_4_2_either_orientation():
    corners = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0], [4.0, 4.0]])
    tris = np.array([[0, 1, 2], [1, 2, 3]])  # second one clockwise
    pts = np.array([[1.0, 1.0], [3.0, 3.0], [5.0, 5.0], [-1.0, 0.5]])
    assert inside_outside(pts, corners, tris).tolist() == [0, 1, -1, -1]


def test_knn_repair_waits_for_k_neighbours():
    # A path 0-1-2-3-4 with only vertex 0 labelled: with K=2 the interior vertices never have two
    # labelled neighbours, so they stay unassigned (the rule keeps regions from being guessed).
    i = np.array([0, 1, 2, 3])
    adj = sp.csr_matrix((np.ones(8), (np.r_[i, i + 1], np.r_[i + 1, i])), shape=(5, 5))
    lab = np.array([7, -1, -1, -1, -1])
    assert knn_repair(lab, adj, k=2).tolist() == [7, -1, -1, -1, -1]
    assert knn_repair(lab, adj, k=1).tolist() == [7, 7, 7, 7, 7]
    pts = np.arange(5.0)[:, None] * np.ones(3)
    assert knn_repair(lab, adj, k=2, points=pts).tolist() == [7] * 5  # then by nearest point


def test_super_triangles_cover_the_canonical_face_without_folds():
    pts = region_points(_CANONICAL_68)
    t = pts[SUPER_TRIANGLES]
    area = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert len(SUPER_TRIANGLES) > 101 and np.all(np.abs(area) > 1e-6)
    assert len(np.unique(np.sign(area))) == 1


def test_super_triangles_stay_unfolded_on_ict_and_label_every_vertex(ict_face):
    v, t, _, lm_idx = ict_face
    lm = v[lm_idx]
    frame = face_frame(lm)
    pts = region_points(frame.project(lm))
    tri = pts[SUPER_TRIANGLES]
    area = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ref = pts_ref = region_points(_CANONICAL_68)[SUPER_TRIANGLES]
    ref_area = np.cross(pts_ref[:, 1] - pts_ref[:, 0], pts_ref[:, 2] - pts_ref[:, 0])
    assert np.mean(np.sign(area) == np.sign(ref_area)) > 0.97  # slivers at the closed lips may flip
    labels = classify_vertices(v, vertex_adjacency(t, len(v)), lm)
    assert labels.min() >= 0 and len(np.unique(labels)) > 0.9 * len(SUPER_TRIANGLES)
    # Mirroring into image space (y, z flipped) gives the same labels.
    flip = np.array([1.0, -1.0, -1.0])
    labels2 = classify_vertices(v * flip, vertex_adjacency(t, len(v)), lm * flip)
    assert np.mean(labels == labels2) > 0.999
    del ref
