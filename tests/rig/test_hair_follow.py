"""Eq. (5.1): strands ride on their root triangles through every blendshape."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.rig.hair import attach_roots, strand_morph_targets
from lifelike.types import Mesh, Strands


def _sheet(n=12):
    ys, xs = np.mgrid[0:n, 0:n].astype(float)
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(n * n)])
    index = np.arange(n * n).reshape(n, n)
    a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel()
    return Mesh(vertices, np.concatenate([np.column_stack([a, c, d]), np.column_stack([a, d, b])]))


def _strands(mesh, rng, count=20):
    roots = np.column_stack([rng.uniform(1, 10, count), rng.uniform(1, 10, count), np.zeros(count)])
    points, counts = [], []
    for root in roots:
        t = np.linspace(0, 1, 6)[:, None]
        points.append(root + t * np.array([0.5, 1.0, -2.0]) + 0.2 * t ** 2 * np.array([0, 1, 0]))
        counts.append(6)
    points = np.concatenate(points)
    tri, bary = attach_roots(mesh, roots)
    return Strands(points=points, counts=np.array(counts), widths=np.ones(len(points)),
                   region=np.zeros(count, np.int64), root_triangle=tri, root_barycentric=bary)


def test_roots_attach_exactly_on_the_surface():
    mesh = _sheet()
    strands = _strands(mesh, np.random.default_rng(0))
    starts = np.concatenate([[0], np.cumsum(strands.counts)[:-1]])
    rebuilt = np.einsum("sk,skd->sd", strands.root_barycentric, mesh.vertices[mesh.triangles[strands.root_triangle]])
    assert np.allclose(rebuilt, strands.points[starts], atol=1e-9)


def test_a_rigid_motion_of_the_skin_moves_the_hair_rigidly():
    mesh = _sheet()
    strands = _strands(mesh, np.random.default_rng(1))
    rotation = Rotation.from_euler("xyz", [20, -35, 10], degrees=True).as_matrix()
    shift = np.array([3.0, -1.0, 2.0])
    moved = mesh.vertices @ rotation.T + shift
    offsets = strand_morph_targets(mesh, strands, (moved - mesh.vertices)[None])
    assert np.allclose(strands.points + offsets[0], strands.points @ rotation.T + shift, atol=1e-9)


def test_a_local_bump_moves_only_the_hair_on_it_and_turns_it():
    mesh = _sheet()
    strands = _strands(mesh, np.random.default_rng(2), count=40)
    delta = np.zeros_like(mesh.vertices)
    near = np.linalg.norm(mesh.vertices[:, :2] - [3, 3], axis=1) < 2.5
    delta[near, 2] = -1.0  # a region lifts toward the camera, like a cheek in a smile
    offsets = strand_morph_targets(mesh, strands, delta[None])[0]
    starts = np.concatenate([[0], np.cumsum(strands.counts)[:-1]])
    corners = mesh.triangles[strands.root_triangle]
    root_motion = np.einsum("sk,skd->sd", strands.root_barycentric, delta[corners])
    assert np.allclose(offsets[starts], root_motion, atol=1e-9)  # roots move exactly with the skin
    still = ~near[corners].any(axis=1)
    per_strand = np.linalg.norm(offsets.reshape(-1, 6, 3), axis=2).max(axis=1)
    assert np.allclose(per_strand[still], 0)
    tilted = near[corners].any(axis=1) & ~near[corners].all(axis=1)  # roots on the slope turn
    tip_vs_root = np.linalg.norm(offsets.reshape(-1, 6, 3)[:, -1] - offsets[starts], axis=1)
    assert (tip_vs_root[tilted] > 1e-3).all()
