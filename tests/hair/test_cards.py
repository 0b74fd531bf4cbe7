"""Hair cards: ribbons along the strands."""

import numpy as np

from lifelike.hair.cards import hair_cards
from lifelike.types import Strands


def test_cards_follow_strands_with_uvs():
    pts = np.array([[0, 0, 0], [0, 5, -1], [0, 10, -2], [10, 0, 0], [15, 0, 0]], float)
    s = Strands(points=pts, counts=np.array([3, 2]), widths=np.array([2, 1, 0, 2, 0.0]), region=np.array([0, 2]))
    mesh = hair_cards(s, min_width=0.1)
    assert mesh.n_vertices == 10 and mesh.n_triangles == 2 * (5 - 2)
    # Each pair straddles its strand point, as wide as the strand there.
    mid = 0.5 * (mesh.vertices[0::2] + mesh.vertices[1::2])
    np.testing.assert_allclose(mid, pts, atol=1e-12)
    width = np.linalg.norm(mesh.vertices[0::2] - mesh.vertices[1::2], axis=1)
    np.testing.assert_allclose(width, [2, 1, 0.1, 2, 0.1])
    assert mesh.uv[:, 0].tolist()[:2] == [0.0, 1.0]
    np.testing.assert_allclose(mesh.uv[0::2, 1], [0, 0.5, 1, 0, 1])
    # Faces the camera: negative signed area as displayed.
    v = mesh.vertices
    t = mesh.triangles
    cross = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    assert np.all(cross[:, 2] <= 1e-12)
    assert np.all(mesh.normals[:, 2] <= 0)
