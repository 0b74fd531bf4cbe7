import numpy as np
import pytest

from lifelike.errors import MeshInputError
from lifelike.rig.geometry import (closest_point_on_triangles, ring_edges, similarity_procrustes,
                                   triangle_flips, validate_mesh_arrays, vertex_adjacency)


def _grid(n):
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tris = np.concatenate([np.stack([a, c, d], 1), np.stack([a, d, b], 1)])
    yy, xx = np.mgrid[0:n, 0:n]
    return np.column_stack([xx.ravel(), yy.ravel(), np.zeros(n * n)]).astype(float), tris


def test_closest_point_matches_dense_sampling():
    rng = np.random.default_rng(0)
    a, b, c = (rng.normal(size=(300, 3)) for _ in range(3))
    p = rng.normal(size=(300, 3)) * 2
    bary, d2 = closest_point_on_triangles(p, a, b, c)
    assert np.all(bary >= -1e-12) and np.allclose(bary.sum(1), 1)
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    assert np.allclose(((q - p) ** 2).sum(1), d2)
    # No sampled point of the triangle is closer than the returned one.
    u, v = np.meshgrid(np.linspace(0, 1, 60), np.linspace(0, 1, 60))
    ok = u + v <= 1
    u, v = u[ok], v[ok]
    samples = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
    sampled = ((samples - p[:, None]) ** 2).sum(2).min(1)
    assert np.all(d2 <= sampled + 1e-12)
    assert np.all(d2 >= sampled - 0.05 * np.sqrt(sampled) - 1e-3)  # the sampling is close to exact


def test_procrustes_recovers_a_similarity():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(68, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    dst = 2.5 * src @ q.T + np.array([1.0, -2.0, 3.0])
    s, r, t = similarity_procrustes(src, dst)
    assert s == pytest.approx(2.5)
    assert np.allclose(r, q) and np.allclose(t, [1, -2, 3])
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_rings_are_disjoint_and_geodesic():
    v, t = _grid(6)
    adj = vertex_adjacency(t, len(v))
    r1, r2 = ring_edges(adj, 2)
    s1, s2 = {tuple(e) for e in r1}, {tuple(e) for e in r2}
    assert not s1 & s2
    centre = 2 * 6 + 2  # vertex (2, 2)
    n1 = {j for i, j in r1 if i == centre} | {i for i, j in r1 if j == centre}
    n2 = {j for i, j in r2 if i == centre} | {i for i, j in r2 if j == centre}
    assert len(n1) == 6  # the diagonal grid: 6 direct neighbours
    assert centre not in n2 and not n1 & n2 and len(n2) == 12


def test_flips_and_validation():
    v, t = _grid(3)
    moved = v.copy()
    moved[4, 0] += 3.0  # drag the centre vertex across its neighbours
    assert triangle_flips(v, v, t) == 0
    assert triangle_flips(v, moved, t) > 0
    with pytest.raises(MeshInputError):
        validate_mesh_arrays(v, t + 100)
    bad = v.copy()
    bad[0, 0] = np.nan
    with pytest.raises(MeshInputError):
        validate_mesh_arrays(bad, t)
