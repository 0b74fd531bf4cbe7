"""Fold repair (rig/folds.py): folds are turned back with little, local change of the expression."""

import numpy as np
import pytest

from lifelike.rig.folds import FoldRepair, folded_triangles
from lifelike.rig.geometry import triangle_flips
from lifelike.rig.templates import template_from_arrays
from lifelike.rig.transfer import ExpressionTransfer
from lifelike.types import Mesh


def _grid(n):
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, c, d], 1), np.stack([a, d, b], 1)])


def test_projection_unfolds_a_pushed_vertex_locally():
    """One vertex of a flat grid pushed 1.6 edges sideways folds the triangles on that side; the
    repair turns them back, moving only vertices near it, and leaves a smooth far field alone."""
    n = 30
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    rest = np.stack([xx.ravel(), yy.ravel(), np.zeros(n * n)], axis=1)
    tris = _grid(n)
    mesh = Mesh(rest, tris)
    delta = np.zeros((n * n, 3), np.float32)
    delta[:, 1] = 0.05 * xx.ravel()  # a smooth shear everywhere: folds nothing
    centre = 15 * n + 15
    delta[centre, 0] += 1.6
    folded = folded_triangles(rest, rest + delta, tris, grow=False)
    assert folded.sum() >= 2
    # Screen: every triangle is a candidate (a large source gradient over one source element).
    repair = FoldRepair(np.zeros(n * n, np.int64), rest, Mesh(rest[:3], np.array([[0, 1, 2]])), mesh)
    out = delta.copy()
    left = repair.repair(out, np.array([1e3], np.float32))
    assert left == 0 and triangle_flips(rest, rest + out, tris) == 0
    change = np.linalg.norm(out - delta, axis=1)
    far = np.linalg.norm(rest - rest[centre], axis=1) > 4.5
    assert np.all(change[far] == 0)  # only the folds' neighbourhood moves
    assert change.max() < 1.6  # less than undoing the push
    assert out[centre, 0] > 0.8  # the pushed vertex keeps most of its move


@pytest.fixture(scope="module")
def noisy_target(ict):
    """A re-meshed ICT identity (about 8k vertices) with Gaussian noise of 0.5 % of the face size,
    the benchmark's noisy kind: edges about as long as the noise, many near-degenerate triangles."""
    from lifelike.rig.landmarks import template_landmarks
    from lifelike.rig.remesh import resample_surface
    from lifelike.testing.faces import sample_identity

    n = ict.face_vertices
    faces = ict.face_triangles()
    rng = np.random.default_rng(7)
    ident = sample_identity(ict, rng, sigma=1.0, clip=3.0)[:n]
    mesh, tri, bary = resample_surface(ident, faces, 8_000, turn_degrees=11.0)
    lm = template_landmarks(mesh)  # on the clean surface, as the benchmark does
    size = float(np.linalg.norm(lm.max(0) - lm.min(0)))
    noisy = Mesh(mesh.vertices + rng.normal(0, 0.005 * size, mesh.vertices.shape), mesh.triangles)
    return noisy, lm, tri, bary


def test_no_folds_on_a_noisy_target(ict, ict_face, noisy_target):
    v, t, d, lm_idx = ict_face
    names = ["jawOpen", "eyeBlink_L", "mouthSmile_R", "browDown_L", "mouthPucker", "cheekSquint_L"]
    idx = [list(ict.expression_names).index(k) for k in names]
    tpl = template_from_arrays(v, t, names, d[idx], v[lm_idx])
    mesh, lm, tri, bary = noisy_target
    xfer = ExpressionTransfer(tpl, mesh, lm)
    out = xfer.transfer(tpl.deltas)
    raw = ExpressionTransfer(tpl, mesh, lm, unfold=False).transfer(tpl.deltas)
    before = [triangle_flips(mesh.vertices, mesh.vertices + raw[k], mesh.triangles) for k in range(len(names))]
    after = [triangle_flips(mesh.vertices, mesh.vertices + out[k], mesh.triangles) for k in range(len(names))]
    assert sum(before) > 20  # the noise does fold without the repair: the test can fail
    assert after == [0] * len(names), dict(zip(names, after))
    # ... at little cost of motion: against the exact answer, as good as without the repair.
    truth = np.einsum("kj,ekjc->ekc", bary, d[idx][:, t[tri]])
    err_out = np.linalg.norm(out - truth, axis=2).mean(axis=1)
    err_raw = np.linalg.norm(raw - truth, axis=2).mean(axis=1)
    motion = np.linalg.norm(truth, axis=2).mean(axis=1)
    assert np.all(err_out - err_raw < 0.02 * motion), (err_out, err_raw, motion)
    change = np.linalg.norm(out - raw, axis=2).sum(axis=1) / np.linalg.norm(raw, axis=2).sum(axis=1)
    assert np.all(change < 0.06), dict(zip(names, change))  # the fills stop at 10 %
