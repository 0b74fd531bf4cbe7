"""Rasteriser tests against geometry with known coverage, depth and barycentrics."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lifelike.render import (
    OrthographicCamera,
    PinholeCamera,
    face_normals,
    interpolate,
    rasterize,
    render,
    render_normals,
    vertex_normals,
)


def _inside_float(tri_xy, px, py):
    """Signed distances (pixels) of points to the three edges; all > 0 inside (either winding)."""
    a, b, c = tri_xy
    area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    s = np.sign(area)
    d = []
    for p, q in ((a, b), (b, c), (c, a)):
        e = (q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0])
        d.append(s * e / np.hypot(q[0] - p[0], q[1] - p[1]))
    return np.min(d, axis=0)


def _grid(n, spacing=1.0, jitter=0.0, rng=None, origin=(2.0, 2.0)):
    """An n x n-quad grid mesh (two triangles per quad) in image space."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="xy")
    xy = np.stack([i.ravel(), j.ravel()], axis=1) * spacing + np.asarray(origin)
    if jitter:
        inner = ((i > 0) & (i < n) & (j > 0) & (j < n)).ravel()
        xy[inner] += rng.uniform(-jitter, jitter, (inner.sum(), 2)) * spacing
    v = np.c_[xy, np.zeros(len(xy))]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, tris


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_triangle_coverage_depth_and_barycentrics(seed):
    rng = np.random.default_rng(seed)
    w, h = 80, 60
    v = np.c_[rng.uniform(-5, w + 5, 3), rng.uniform(-5, h + 5, 3), rng.uniform(1, 10, 3)]
    f = rasterize(v, [[0, 1, 2]], w, h)
    py, px = np.mgrid[0:h, 0:w]
    dist = _inside_float(v[:, :2], px, py)
    clear = np.abs(dist) > 1e-2  # away from the 1/256-pixel snapping band
    np.testing.assert_array_equal(f.mask[clear], (dist > 0)[clear])
    m = f.mask
    # The barycentrics reproduce the pixel centre and the depth is their blend of z.
    pos = f.barycentric[m] @ v[:, :2]
    np.testing.assert_allclose(pos, np.c_[px[m], py[m]], atol=1e-6)
    np.testing.assert_allclose(f.depth[m], f.barycentric[m] @ v[:, 2], atol=1e-9)
    assert np.all(np.isinf(f.depth[~m])) and np.all(f.triangle[~m] == -1)
    assert np.all(f.barycentric[~m] == 0)


def test_quad_covers_exact_pixel_rectangle():
    # Corners at pixel centres: the top-left rule keeps the left/top edges, drops right/bottom.
    v = np.array([[10, 5, 1], [30, 5, 1], [30, 20, 1], [10, 20, 1]], float)
    f = rasterize(v, [[0, 1, 2], [0, 2, 3]], 40, 30)
    expected = np.zeros((30, 40), bool)
    expected[5:20, 10:30] = True  # rows 5..19, columns 10..29: 20 x 15 = the quad's area
    np.testing.assert_array_equal(f.mask, expected)
    assert f.mask.sum() == 300


def test_large_triangle_is_tiled_exactly():
    w = h = 700
    v = np.array([[-50.3, 10.2, 1.0], [900.7, 40.1, 2.0], [120.4, 650.9, 3.0]])
    f = rasterize(v, [[0, 1, 2]], w, h, chunk_pixels=50_000)
    py, px = np.mgrid[0:h, 0:w]
    dist = _inside_float(v[:, :2], px, py)
    clear = np.abs(dist) > 1e-2
    np.testing.assert_array_equal(f.mask[clear], (dist > 0)[clear])


@pytest.mark.parametrize("jitter,spacing", [(0.0, 1.0), (0.0, 3.0), (0.24, 2.5), (0.2, 1.3)])
def test_grid_mesh_has_no_cracks_and_no_double_coverage(jitter, spacing):
    rng = np.random.default_rng(7)
    n = 9
    v, tris = _grid(n, spacing, jitter, rng)
    size = int(np.ceil(n * spacing + 6))
    count = np.zeros((size, size), int)
    for t in tris:  # each triangle on its own: the z-buffer cannot hide a double cover
        count += rasterize(v, t[None], size, size).mask
    assert count.max() == 1
    whole = rasterize(v, tris, size, size).mask
    np.testing.assert_array_equal(whole, count == 1)
    # Inside the grid's outline every pixel centre is covered exactly once.
    lo, hi = 2.0, 2.0 + n * spacing
    c = np.arange(size)
    inner = (c > lo) & (c < hi)
    assert np.all(count[np.ix_(inner, inner)] == 1)


def test_fan_around_a_pixel_centre_vertex_covers_it_once():
    centre = np.array([10.0, 10.0])
    ang = np.linspace(0, 2 * np.pi, 9)[:-1] + 0.1
    ring = centre + 6 * np.c_[np.cos(ang), np.sin(ang)]
    v = np.c_[np.vstack([centre, ring]), np.zeros(9)]
    tris = np.array([[0, 1 + k, 1 + (k + 1) % 8] for k in range(8)])
    count = sum(rasterize(v, t[None], 21, 21).mask.astype(int) for t in tris)
    assert count[10, 10] == 1 and count.max() == 1


def test_z_test_keeps_the_nearer_triangle_in_any_order():
    near = np.array([[5, 5, 1.0], [35, 5, 1.0], [5, 35, 1.0]])
    far = np.array([[2, 2, 5.0], [38, 2, 5.0], [20, 38, 5.0]])
    v = np.vstack([far, near])
    for tris in ([[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]):
        f = rasterize(v, tris, 40, 40)
        tri_near = 1 if tris[1] == [3, 4, 5] else 0
        assert f.triangle[10, 10] == tri_near and f.depth[10, 10] == pytest.approx(1.0)
        assert f.depth[3, 20] == pytest.approx(5.0)
    # Interpenetrating planes: each pixel shows whichever is nearer there.
    a = np.array([[0, 0, 0.0], [40, 0, 10.0], [0, 40, 0.0]])
    b = np.array([[0, 0, 5.0], [40, 0, 5.0], [0, 40, 5.0]])
    f = rasterize(np.vstack([a, b]), [[0, 1, 2], [3, 4, 5]], 40, 40)
    m = f.mask
    np.testing.assert_allclose(f.depth[m], np.minimum(np.mgrid[0:40, 0:40][1] * 0.25, 5.0)[m])


def test_backface_culling_uses_the_mesh_winding():
    front = np.array([[5, 5, 0.0], [5, 30, 0.0], [30, 5, 0.0]])  # negative signed area (y down)
    back = front[[0, 2, 1]]
    assert rasterize(front, [[0, 1, 2]], 40, 40, cull_backfaces=True).mask.sum() > 0
    assert rasterize(back, [[0, 1, 2]], 40, 40, cull_backfaces=True).mask.sum() == 0
    assert face_normals(front, [[0, 1, 2]])[0] @ [0, 0, -1] == pytest.approx(1.0)


def test_chunking_does_not_change_the_result():
    v, tris = _grid(20, 4.7, 0.3, np.random.default_rng(3))
    v[:, 2] = np.random.default_rng(4).uniform(0, 1, len(v))
    a = rasterize(v, tris, 100, 100)
    b = rasterize(v, tris, 100, 100, chunk_pixels=97)
    np.testing.assert_array_equal(a.triangle, b.triangle)
    np.testing.assert_array_equal(a.barycentric, b.barycentric)


def test_sphere_area_depth_and_normals():
    r, c, size = 40.0, 50.0, 101
    s = trimesh.creation.icosphere(subdivisions=5, radius=r)
    v = s.vertices + [c, c, 100.0]
    # trimesh winds outward; in image space (y down) that is the Mesh convention's front faces.
    frags, normals = render_normals(v, s.faces, size, size, cull_backfaces=True)
    py, px = np.mgrid[0:size, 0:size]
    rr = np.hypot(px - c, py - c)
    m = frags.mask & (rr < r - 1)
    assert abs(frags.mask.sum() - np.pi * r * r) < 2 * np.pi * r * 0.5  # within half a pixel ring
    true_z = 100.0 - np.sqrt(np.maximum(r * r - rr**2, 0))
    assert np.abs(frags.depth[m] - true_z[m]).max() < 0.05
    true_n = np.dstack([px - c, py - c, true_z - 100.0]) / r
    cos = np.sum(normals[m] * true_n[m], axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0
    vn = vertex_normals(v, s.faces)
    assert np.min(np.sum(vn * s.vertices / r, axis=1)) > 0.999


def test_interpolate_reproduces_linear_functions():
    v, tris = _grid(8, 5.0, 0.3, np.random.default_rng(5))
    v[:, 2] = 2.0 + 0.1 * v[:, 0]
    f = rasterize(v, tris, 50, 50)
    vals = np.c_[v[:, 0], 3 * v[:, 1] - v[:, 0], np.ones(len(v))]
    out = interpolate(f, vals)
    py, px = np.mgrid[0:50, 0:50]
    m = f.mask
    np.testing.assert_allclose(out[m], np.c_[px[m], 3 * py[m] - px[m], np.ones(m.sum())], atol=1e-6)
    assert np.all(out[~m] == 0)
    np.testing.assert_allclose(interpolate(f, v[:, 0])[m], px[m], atol=1e-6)


def test_pinhole_projection_and_perspective_correct_interpolation():
    cam = PinholeCamera(64, 48, focal=50.0, cx=31.5, cy=23.5)
    p = np.array([[0.0, 0.0, 2.0], [1.0, -0.5, 4.0]])
    np.testing.assert_allclose(cam.project(p), [[31.5, 23.5, 2.0], [44.0, 17.25, 4.0]])
    assert np.isnan(cam.project([[0.0, 0.0, -1.0]])[0, 0])
    # A tilted square, far side at 3x the depth of the near side.
    quad = np.array([[-1, -1, 2.0], [1, -1, 2.0], [1, 1, 6.0], [-1, 1, 6.0]])
    f = render(quad, [[0, 2, 1], [0, 3, 2]], cam)
    m = f.mask
    assert m.sum() > 300
    py, px = np.mgrid[0:48, 0:64]
    # Ray through each pixel hits the plane Z = 4 + 2 Y.
    ry = (py - cam.cy) / cam.focal
    z_true = 4.0 / (1.0 - 2.0 * ry)
    np.testing.assert_allclose(f.depth[m], z_true[m], rtol=1e-9)
    world = interpolate(f, quad)
    np.testing.assert_allclose(world[m], cam.unproject(px, py, z_true)[m], atol=1e-9)
    # Screen-space (affine) interpolation would be wrong here by a visible amount.
    affine = np.einsum("hwk,hwkc->hwc", f.barycentric, quad[f.triangles[np.maximum(f.triangle, 0)]])
    assert np.abs(affine[m] - world[m]).max() > 0.1


def test_orthographic_camera_is_identity_and_inputs_are_validated():
    cam = OrthographicCamera(10, 10)
    p = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_array_equal(cam.project(p), p)
    with pytest.raises(ValueError):
        rasterize(np.zeros((3, 2)), [[0, 1, 2]], 10, 10)
    with pytest.raises(ValueError):
        rasterize(np.zeros((3, 3)), [[0, 1, 3]], 10, 10)
    with pytest.raises(ValueError):
        rasterize(np.zeros((3, 3)), [[0, 1, 2]], 0, 10)
    # NaN and degenerate triangles are skipped, not drawn.
    v = np.array([[1, 1, 0], [8, 1, 0], [1, 8, 0], [np.nan, 0, 0]], float)
    assert rasterize(v, [[0, 1, 3], [0, 0, 1]], 10, 10).mask.sum() == 0


def test_frame_points_places_a_y_up_model_in_image_space():
    from lifelike.render.camera import frame_points

    # A front-facing (toward +Z) Y-up triangle, counter-clockwise seen from +Z.
    model = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]])
    p = frame_points(model, 100, 80, fill=0.5)
    assert p[2, 1] < p[0, 1]  # Y up -> smaller row
    assert p[2, 2] < p[0, 2] and p[:, 2].min() == 0.0  # nearer the viewer -> smaller depth
    span = p.max(0) - p.min(0)
    assert max(span[0] / 100, span[1] / 80) == pytest.approx(0.5)
    np.testing.assert_allclose((p.max(0) + p.min(0))[:2] / 2, [49.5, 39.5])
    # glTF's counter-clockwise front face stays a front face (visible with culling).
    f = render(p, [[0, 1, 2]], OrthographicCamera(100, 80), cull_backfaces=True)
    assert f.mask.sum() > 0 and face_normals(p, [[0, 1, 2]])[0, 2] < 0


def test_edge_cases_empty_offscreen_and_guard_band():
    # Nothing to draw: empty output of the right shape.
    f = rasterize(np.zeros((0, 3)), np.zeros((0, 3), np.int64), 7, 5)
    assert f.mask.shape == (5, 7) and not f.mask.any() and f.barycentric.shape == (5, 7, 3)
    # Entirely off-screen, and a triangle covering the whole image including border centres.
    off = np.array([[-30, -30, 0], [-10, -30, 0], [-30, -10, 0]], float)
    assert not rasterize(off, [[0, 1, 2]], 20, 20).mask.any()
    big = np.array([[-100, -100, 1], [300, -100, 1], [-100, 300, 1]], float)
    assert rasterize(big, [[0, 1, 2]], 20, 20).mask.all()
    # A vertex beyond the 2**20-pixel guard band cannot be rasterised exactly: skipped.
    far = np.array([[0, 0, 0], [2.0**21, 0, 0], [0, 10, 0]])
    assert not rasterize(far, [[0, 1, 2]], 20, 20).mask.any()
    # Pinhole: a triangle crossing the camera plane is skipped (no near-plane clipping).
    cam = PinholeCamera(20, 20, 10.0, 9.5, 9.5)
    crossing = np.array([[0, 0, -1.0], [1, 0, 2.0], [0, 1, 2.0]])
    assert not render(crossing, [[0, 1, 2]], cam).mask.any()
