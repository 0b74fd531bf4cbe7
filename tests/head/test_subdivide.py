"""The face skin's fixed refinement: crack-free, carried per vertex, displaced as the bake measured."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lifelike.head.subdivide import (
    displace, face_region, faded, finer_than, limit_offsets, refine_triangles, refined_samples, refined_template,
    stretch,
)
from lifelike.head.template import boundary_loops


def _edge_counts(triangles: np.ndarray) -> dict:
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    keys, counts = np.unique(edges, axis=0, return_counts=True)
    return dict(zip(map(tuple, keys), counts))


def _grid(n: int = 6):
    """A flat ``n x n`` vertex grid (two triangles a cell), all weld to themselves."""
    yy, xx = np.mgrid[0:n, 0:n]
    v = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(n * n)]).astype(float)
    i = (yy[:-1, :-1] * n + xx[:-1, :-1]).ravel()
    tris = np.concatenate([np.column_stack([i, i + 1, i + n + 1]), np.column_stack([i, i + n + 1, i + n])])
    return v, tris


@pytest.mark.parametrize("levels", [1, 2])
def test_a_refined_patch_of_a_grid_has_no_crack(levels):
    """Half a grid refined: its border with the other half is closed (no T-junction: the only
    boundary is the grid's outline, as long as before) and no triangle is flipped or degenerate."""
    v, tris = _grid()
    region = v[tris].mean(axis=1)[:, 0] < 2.4
    ref = refine_triangles(v, tris, np.arange(len(v)), region, levels)
    fine = ref.weights @ v
    counts = _edge_counts(ref.triangles)
    assert max(counts.values()) == 2
    border = [e for e, c in counts.items() if c == 1]
    length = sum(np.linalg.norm(fine[a] - fine[b]) for a, b in border)
    assert length == pytest.approx(4 * (6 - 1))
    area = np.cross(fine[ref.triangles[:, 1]] - fine[ref.triangles[:, 0]], fine[ref.triangles[:, 2]] - fine[ref.triangles[:, 0]])[:, 2]
    assert (area > 1e-9).all() and area.sum() / 2 == pytest.approx(25.0)
    assert ref.n_vertices > len(v) and np.allclose(ref.weights[: len(v)].toarray(), np.eye(len(v)))
    # each refined triangle's corners sit where its parent's barycentrics say
    parent_corners = v[tris[ref.parent]]
    assert np.allclose(np.einsum("mij,mjd->mid", ref.corners, parent_corners), fine[ref.triangles])


def test_the_refined_head_is_closed_but_at_the_neck_and_carries_its_shapes(template):
    """The default refinement of the template's face: the welded skin keeps one boundary loop (the
    neck's) and every edge in at most two triangles (a crack at the region's border or along a UV
    seam would add boundary loops); each new vertex is the midpoint of a template edge and its 59
    blendshape deltas are its two parents' mean; the landmarks stay where they were."""
    refined, ref = refined_template(template, 1)
    n = len(template.mesh.vertices)
    assert ref.n_vertices > n + 3000  # the face is refined
    skin = refined.weld[refined.skin_triangles]
    assert max(_edge_counts(skin).values()) == 2
    loops = boundary_loops(skin)
    assert len(loops) == 1 and len(loops[0]) == len(boundary_loops(template.weld[template.skin_triangles])[0])
    # midpoints of template edges (found by position, not through the refinement's weights)
    tri = template.mesh.triangles
    a, b = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]).T
    mids = 0.5 * (template.mesh.vertices[a] + template.mesh.vertices[b])
    uv_mids = 0.5 * (template.mesh.uv[a] + template.mesh.uv[b])
    new = refined.mesh.vertices[n:]
    dist, k = cKDTree(np.column_stack([mids, uv_mids])).query(np.column_stack([new, refined.mesh.uv[n:]]))
    assert dist.max() < 1e-9
    mean = 0.5 * (template.deltas[:, a[k]] + template.deltas[:, b[k]])
    np.testing.assert_allclose(refined.deltas[:, n:], mean, atol=1e-7)
    np.testing.assert_array_equal(refined.deltas[:, :n], template.deltas)
    assert (refined.part[n:] == 0).all()
    for triangle, bary in ((refined.landmark_triangle, refined.landmark_barycentric),
                           (refined.margin_triangle, refined.margin_barycentric)):
        assert bary.min() > -1e-9
    on = np.einsum("kj,kjd->kd", refined.landmark_barycentric, refined.mesh.vertices[refined.mesh.triangles[refined.landmark_triangle]])
    np.testing.assert_allclose(on, np.einsum("kj,kjd->kd", template.landmark_barycentric,
                                             template.mesh.vertices[tri[template.landmark_triangle]]), atol=1e-9)
    # the region is the face: the nose tip's triangle is refined, the crown's is not
    region = face_region(template.mesh.vertices, template.skin_triangles, template.landmarks)
    top = np.argmax(template.mesh.vertices[template.skin_triangles].mean(axis=1)[:, 1])
    assert 1000 < region.sum() < 0.6 * len(region) and not region[top]


def test_displaced_vertices_reproduce_a_synthetic_bump():
    """A bump in the map, on a flat grid: every refined vertex moves along its normal by the map at
    its UV, so the new vertices at the bump's top hold the height the coarse ones missed; the two
    copies of a vertex split along a seam move alike."""
    v, tris = _grid(5)
    ref = refine_triangles(v, tris, np.arange(len(v)), np.ones(len(tris), bool), 1)
    fine = ref.weights @ v
    uv = fine[:, :2] / 4.0
    size = 64
    yy, xx = np.mgrid[0:size, 0:size]
    u, vv = (xx + 0.5) / size, 1 - (yy + 0.5) / size
    bump = 2.0 * np.exp(-((u - 0.625) ** 2 + (vv - 0.375) ** 2) / (2 * 0.06 ** 2))  # top at grid (2.5, 1.5): a midpoint
    normals = np.tile([0.0, 0.0, 1.0], (len(fine), 1))
    moved = displace(fine, normals, uv, ref.weld, bump)
    truth = 2.0 * np.exp(-((uv[:, 0] - 0.625) ** 2 + (uv[:, 1] - 0.375) ** 2) / (2 * 0.06 ** 2))
    assert np.abs(moved[:, 2] - truth).max() < 0.05
    assert np.abs(moved[:, :2] - fine[:, :2]).max() == 0
    assert moved[:, 2].max() > 1.9 and moved[: len(v), 2].max() < 1.0  # only the refinement reaches the top
    # a vertex split in two along a seam reads two texels; both copies take their mean
    weld = np.concatenate([ref.weld, [ref.weld[0]]])
    twice = displace(np.vstack([fine, fine[:1]]), np.vstack([normals, normals[:1]]), np.vstack([uv, [[0.625, 0.375]]]),
                     weld, bump)
    assert twice[0, 2] == twice[-1, 2] == pytest.approx(0.5 * (bump.max() + moved[0, 2]), abs=0.05)


def test_offsets_that_would_fold_or_stretch_a_triangle_are_held_back():
    """A spike of 3 units on one vertex of a unit grid turns its triangles by ~70 degrees: the guard
    shrinks it until none turns past 45 or stretches past 2; a gentle bump is left alone."""
    v, tris = _grid(6)
    normals = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    weld = np.arange(len(v))
    spike = np.zeros(len(v))
    spike[14] = 3.0
    d = limit_offsets(spike, [(v, normals)], [tris], weld, v)
    moved = v + d[:, None] * normals
    turned = np.degrees(np.arccos(np.clip(np.abs(np.cross(moved[tris[:, 1]] - moved[tris[:, 0]],
                                                          moved[tris[:, 2]] - moved[tris[:, 0]]))[:, 2]
                                          / np.linalg.norm(np.cross(moved[tris[:, 1]] - moved[tris[:, 0]],
                                                                    moved[tris[:, 2]] - moved[tris[:, 0]]), axis=1), 0, 1)))
    assert 0 < d[14] < 3.0 and turned.max() <= 45.0 and stretch(v, moved, tris).max() <= 2.0
    gentle = 0.2 * np.exp(-((v[:, 0] - 2.5) ** 2 + (v[:, 1] - 2.5) ** 2) / 2.0)
    np.testing.assert_array_equal(limit_offsets(gentle, [(v, normals)], [tris], weld, v), gentle)


def test_the_map_fades_beside_the_texels_the_bake_did_not_measure():
    seen = np.zeros((32, 32), bool)
    seen[:, :16] = True
    covered = np.ones_like(seen)
    covered[:, 28:] = False  # outside the islands: not a reason to fade
    seen[:, 28:] = False
    d = faded(np.ones((32, 32)), seen, covered, radius=4.0)
    assert d[:, :10].min() == 1.0 and d[:, 15].max() < 0.3 and d[:, 16:28].max() == 0.0
    seen[:, 16:] = True
    np.testing.assert_array_equal(faded(np.ones((32, 32)), seen, covered, radius=4.0), 1.0)


def test_the_vertices_take_the_relief_finer_than_the_templates_spacing():
    """A slope and a fold one texel wide: the slope (what the template's vertices hold) is taken
    off, the fold kept; unmeasured texels give nothing."""
    yy, xx = np.mgrid[0:64, 0:64].astype(float)
    fold = -0.8 * np.exp(-((xx - 32) ** 2) / 2.0)
    seen = np.ones((64, 64), bool)
    seen[:, 56:] = False
    band = finer_than(np.where(seen, 0.05 * xx + fold, 0.0), seen, radius=4.0)
    inner = (slice(8, 56), slice(8, 48))
    assert np.abs(band - fold)[inner].max() < 0.25 * 0.8  # the average takes a quarter of the fold with it
    assert band[:, 32].mean() < -0.55 and (band[:, 56:] == 0).all()


def test_refined_texels_agree_with_a_rasterised_refined_layout(template):
    """The refined skin's texel samples derived from the coarse ones interpolate as a raster of the
    refined layout does (the normal map is baked again on them)."""
    from lifelike.head.output import _skin_triangles, _split
    from lifelike.head.texels import texel_samples

    refined, ref = refined_template(template, 1)
    coarse = _split(template, template.mesh.vertices)[0]["skin"]
    fine = _split(refined, refined.mesh.vertices)[0]["skin"]
    size = 256
    before, raster = texel_samples(coarse, size), texel_samples(fine, size)
    derived = refined_samples(before, ref, _skin_triangles(template), fine, _skin_triangles(refined))
    key = lambda s: s.rows * size + s.cols  # noqa: E731
    common, i, j = np.intersect1d(key(derived), key(raster), return_indices=True)
    assert len(common) >= len(raster.rows) - 2  # a texel centre on an island's outline may go either way
    np.testing.assert_allclose(derived.interpolate(fine.vertices)[i], raster.interpolate(fine.vertices)[j],
                               atol=1e-6)  # metres; the raster's barycentrics are float32
    np.testing.assert_allclose(derived.interpolate(fine.vertices), before.interpolate(coarse.vertices), atol=1e-9)
