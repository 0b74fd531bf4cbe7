"""Transfers with exact answers (identity, rigid + scale, ICT ground truth)."""

import numpy as np
import pytest

from lifelike.rig.mapping import build_mapping
from lifelike.rig.remesh import resample_surface
from lifelike.rig.templates import template_from_arrays
from lifelike.rig.transfer import ExpressionTransfer, transfer_expressions
from lifelike.types import Mesh


def test_identity_transfer_returns_the_template_deltas(ict_face):
    v, t, d, lm = ict_face
    m = build_mapping(v, t, v[lm], v, t, v[lm])
    assert np.abs(m.apply(d) - d).max() < 1e-9 * np.abs(d).max() + 1e-12
    # Every vertex maps onto one of its own triangles at distance 0.
    assert np.all(m.distance < 1e-9)


def test_moved_and_scaled_target_gets_moved_and_scaled_expressions(ict_face):
    v, t, d, lm = ict_face
    tpl = template_from_arrays(v, t, [f"e{k}" for k in range(8)], d[:8], v[lm])
    a = np.radians(35.0)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]) @ np.diag([1, -1, -1])
    move = lambda x: 1.7 * x @ rot.T + np.array([100.0, 50.0, -20.0])  # noqa: E731
    target = Mesh(move(v), t)
    rig = transfer_expressions(tpl, target, move(v[lm]), smooth=False, unfold=False)
    expected = 1.7 * d[:8] @ rot.T
    assert np.abs(rig.deltas - expected).max() < 1e-5 * np.abs(expected).max()
    # With the smoothing and the unfolding: the same result, moved and scaled.
    here = transfer_expressions(tpl, Mesh(v, t), v[lm]).deltas.astype(np.float64)
    moved = transfer_expressions(tpl, target, move(v[lm])).deltas
    assert np.abs(moved - 1.7 * here @ rot.T).max() < 1e-4 * np.abs(expected).max()


@pytest.fixture(scope="module")
def remeshed_identity(ict):
    from lifelike.testing.faces import sample_identity

    n = ict.face_vertices
    faces = ict.face_triangles()
    rng = np.random.default_rng(11)
    ident = sample_identity(ict, rng, sigma=1.0, clip=3.0)[:n]  # all 100 modes
    mesh, tri, bary = resample_surface(ident, faces, 12_000, turn_degrees=23.0)
    truth = np.einsum("kj,ekjc->ekc", bary, ict.expression_deltas[:, :n][:, faces[tri]].astype(np.float64))
    return ident, mesh, truth


def test_ict_ground_truth_on_a_remeshed_identity(ict, ict_face, remeshed_identity):
    from lifelike.rig.landmarks import template_landmarks

    v, t, d, lm_idx = ict_face
    ident, mesh, truth = remeshed_identity
    tpl = template_from_arrays(v, t, list(ict.expression_names), d, template_landmarks(Mesh(v, t)))
    # Automatic landmarks on both. This grid bridges the closed lips (no lip cut), and the exact
    # answer folds the bridge (mouthClose, mouthRoll); the unfolding would fill it, so it is off
    # here (the benchmark measures the default on grids cut along the lips, as photo meshes are).
    xfer = ExpressionTransfer(tpl, mesh, template_landmarks(mesh), unfold=False)
    out = xfer.transfer(d)
    size = xfer.mapping.face_size
    err = np.linalg.norm(out - truth, axis=2).mean(axis=1)  # per expression
    motion = np.linalg.norm(truth, axis=2).mean(axis=1)
    assert err.mean() < 0.02 * size and err.max() < 0.04 * size
    moving = motion > 0.01  # cm: skip the pupil shapes that do not move the face
    # Far better than transferring nothing. Part of what is left is by construction: ICT's deltas
    # do not grow with the face, ours follow the Procrustes scale (a few % between identities).
    assert np.all(err[moving] < 0.3 * motion[moving])
    assert np.median(err[moving] / motion[moving]) < 0.2


def test_round_trip_recovers_the_motion(ict, ict_face, remeshed_identity):
    v, t, d, lm_idx = ict_face
    ident, mesh, _ = remeshed_identity
    names = ["jawOpen", "mouthSmile_L", "browInnerUp_R", "eyeBlink_L"]
    idx = [list(ict.expression_names).index(n) for n in names]
    tpl = template_from_arrays(v, t, names, d[idx], v[lm_idx])
    fwd = ExpressionTransfer(tpl, mesh, ident[lm_idx])
    back_tpl = template_from_arrays(mesh.vertices, mesh.triangles, names, fwd.transfer(d[idx]), ident[lm_idx])
    # Back onto ICT's own mesh without unfolding: ICT's jawOpen turns 32 of its own triangles over.
    bwd = ExpressionTransfer(back_tpl, Mesh(v, t), v[lm_idx], unfold=False)
    back = bwd.transfer(back_tpl.deltas)
    on_target = bwd.mapping.distance < 0.01 * bwd.mapping.face_size
    for k in range(len(names)):
        err = np.linalg.norm(back[k] - d[idx][k], axis=1)[on_target].mean()
        motion = np.linalg.norm(d[idx][k], axis=1)[on_target].mean()
        assert 1 - err / motion > 0.85, names[k]


def test_symmetric_mapping_is_inverse_consistent(ict, ict_face, remeshed_identity):
    """Source -> target -> source lands where it started: both faces meet half-way, so the two
    directions use the same correspondence (the one-sided spline warp does not)."""
    from lifelike.rig.transfer import build_symmetric_mapping

    v, t, _, lm_idx = ict_face
    ident, mesh, _ = remeshed_identity
    ls, lt = v[lm_idx], ident[lm_idx]

    def round_trip(build):
        fwd = build(v, t, ls, mesh.vertices, mesh.triangles, lt)
        bwd = build(mesh.vertices, mesh.triangles, lt, v, t, ls)
        landed = np.einsum("kj,kjc->kc", fwd.barycentric, v[t[fwd.source_triangle]])  # per grid vertex
        back = np.einsum("kj,kjc->kc", bwd.barycentric, landed[mesh.triangles[bwd.source_triangle]])
        on = bwd.distance < 0.01 * bwd.face_size
        return np.linalg.norm(back - v, axis=1)[on]

    sym, one_sided = round_trip(build_symmetric_mapping), round_trip(build_mapping)
    size = float(np.linalg.norm(ls.max(0) - ls.min(0)))
    assert np.median(sym) < 0.6 * np.median(one_sided)
    assert np.percentile(sym, 90) < 0.01 * size  # 9 in 10 within 2 mm on a 20 cm face


def test_one_shape_equals_the_batch_and_the_one_sided_path_runs(ict_face, remeshed_identity):
    v, t, d, lm_idx = ict_face
    ident, mesh, _ = remeshed_identity
    tpl = template_from_arrays(v, t, ["a", "b", "c"], d[[0, 20, 24]], v[lm_idx])
    xfer = ExpressionTransfer(tpl, mesh, ident[lm_idx])
    batch = xfer.transfer(tpl.deltas)
    assert batch.shape == (3, mesh.n_vertices, 3) and batch.dtype == np.float32
    assert np.array_equal(xfer.transfer(tpl.deltas[1]), batch[1])  # shapes are independent
    # The one-sided mapping with the local frame correction of Eq. (4.6) goes through mapping.apply.
    local = ExpressionTransfer(tpl, mesh, ident[lm_idx], symmetric=False, frame_correction=0.5)
    assert local._linear is None
    moved = np.linalg.norm(batch, axis=2).max(axis=1)
    assert np.all(np.abs(local.transfer(tpl.deltas) - batch).max(axis=(1, 2)) < 0.5 * moved)


def test_symmetric_with_frame_correction_is_refused_naming_both_parameters(ict_face):
    """The half-way mapping has no local frame correction: asking for both is an error, not a
    silent switch to the one-sided mapping."""
    from lifelike.errors import UsageError

    v, t, d, lm = ict_face
    tpl = template_from_arrays(v, t, ["a"], d[:1], v[lm])
    with pytest.raises(UsageError) as caught:
        ExpressionTransfer(tpl, Mesh(v, t), v[lm], frame_correction=0.5)
    assert caught.value.parameters == ("frame_correction", "symmetric")
    assert "--frame-correction" in caught.value.message_for({"frame_correction": "--frame-correction"})


def test_element_matching_refuses_an_unknown_projection():
    from lifelike.rig.mapping import ElementMatching

    with pytest.raises(ValueError, match="projection"):
        ElementMatching(projection="sideways")
