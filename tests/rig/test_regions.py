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


def test_lip_sides_are_topological_and_agree_across_identities(ict, ict_face):
    """The same ICT vertex gets the same lip on any identity (the labels follow the mesh, not the
    landmark line), while a frontal-plane rule on the landmark line alone mislabels the band."""
    from lifelike.rig.regions import lip_sides
    from lifelike.testing.faces import sample_identity

    v, t, _, lm_idx = ict_face
    ident = sample_identity(ict, np.random.default_rng(3))[: len(v)]
    a, b = lip_sides(v, t, v[lm_idx]), lip_sides(ident, t, ident[lm_idx])
    labelled = (a != 0) & (b != 0)
    assert (a == 1).sum() > 300 and (a == -1).sum() > 300
    frame = face_frame(v[lm_idx])
    q = frame.project(v[lm_idx])
    line = np.stack([q[60], 0.5 * (q[61] + q[67]), 0.5 * (q[62] + q[66]), 0.5 * (q[63] + q[65]), q[64]])
    line = line[np.argsort(line[:, 0])]
    p = frame.project(v)
    # Deep in the mouth corners, where the lips join, either side is as near (2 % of the labels).
    across = (p[:, 0] - line[0, 0]) / (line[-1, 0] - line[0, 0])
    middle = labelled & (across > 0.1) & (across < 0.9)
    assert np.mean(a[labelled] == b[labelled]) > 0.97
    assert np.mean(a[middle] == b[middle]) > 0.999
    # Inside the ambiguous band the side comes from the mesh: the naive side of the mouth line
    # (the sign of the frontal offset) disagrees with it on part of the band.
    dy = p[:, 1] - np.interp(p[:, 0], line[:, 0], line[:, 1])
    size = float(np.linalg.norm(v[lm_idx].max(0) - v[lm_idx].min(0)))
    band = (a != 0) & (np.abs(dy) < 0.02 * size)
    assert band.sum() > 100 and np.any(np.sign(dy[band]) != a[band])


def test_split_lips_keeps_each_lip_on_its_own_lip(ict, ict_face):
    """ICT's vertices mapped onto a re-meshed identity (the benchmark's back leg): with the lip
    split none lands on an element of the other lip; without it some at the contact line do."""
    from lifelike.rig.mapping import ElementMatching, build_mapping
    from lifelike.rig.regions import lip_sides
    from lifelike.rig.remesh import resample_surface
    from lifelike.testing.faces import sample_identity

    v, t, _, lm_idx = ict_face
    ident = sample_identity(ict, np.random.default_rng(11))[: len(v)]
    grid, _, _ = resample_surface(ident, t, 12_000, turn_degrees=23.0)
    lm_grid = ident[lm_idx]
    side_grid, side_ict = lip_sides(grid.vertices, grid.triangles, lm_grid), lip_sides(v, t, v[lm_idx])

    def crossed(split):
        m = build_mapping(grid.vertices, grid.triangles, lm_grid, v, t, v[lm_idx],
                          matching=ElementMatching(split_lips=split))
        under = side_grid[grid.triangles[m.source_triangle]]  # (n_ict, 3) sides of the element's corners
        return int(np.sum((side_ict != 0) & (under == -side_ict[:, None]).any(axis=1)))

    assert crossed(True) == 0
    assert crossed(False) > 10
