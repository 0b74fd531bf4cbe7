"""The coarse triangulation is a clean manifold like MediaPipe's canonical mesh; the pixel-aligned
surface is smooth, camera-facing and accurate in depth on renders with known geometry, and reaches
the hairline."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lifelike.face.coarse import coarse_mesh, coarse_triangles, extended_surface, grid_mesh, pixel_surface
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import FACE_OVAL, face_masks, skin_beyond_oval
from lifelike.io.images import load_photo, photo_from_array
from lifelike.render.raster import rasterize
from lifelike.types import Mesh

from shared_data import CANONICAL_NPZ, shared


def _boundary_loops(triangles):
    mesh = trimesh.Trimesh(np.zeros((triangles.max() + 1, 3)), triangles, process=False)
    edges = mesh.edges_sorted
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique[counts == 1]


def test_triangulation_is_a_manifold_disk_bounded_by_the_face_oval():
    triangles = coarse_triangles()
    assert triangles.shape == (898, 3)
    assert len(np.unique(np.sort(triangles, axis=1), axis=0)) == 898  # no duplicates
    assert set(np.unique(triangles)) == set(range(468))  # every mesh landmark, no iris point
    mesh = trimesh.Trimesh(np.random.default_rng(0).random((468, 3)), triangles, process=False)
    assert mesh.is_winding_consistent
    assert mesh.euler_number == 1  # a disk
    boundary = _boundary_loops(triangles)
    oval = FACE_OVAL
    oval_edges = {tuple(sorted((oval[i], oval[(i + 1) % len(oval)]))) for i in range(len(oval))}
    assert {tuple(e) for e in boundary} == oval_edges


def test_covers_the_same_surface_as_the_canonical_mesh():
    data = np.load(shared(CANONICAL_NPZ), allow_pickle=False)
    vertices, canonical = data["verts"].astype(np.float64), data["tris"].astype(np.int64)
    # Frontal image of the canonical face (y up, z toward the viewer -> image space), 800 px wide.
    scale = 800 / np.ptp(vertices[:, 0]) * 0.9
    image = np.column_stack([(vertices[:, 0] - vertices[:, 0].min()) * scale + 40,
                             (vertices[:, 1].max() - vertices[:, 1]) * scale + 40,
                             -vertices[:, 2] * scale])
    size = (int(image[:, 1].max()) + 41, 881)
    ours = rasterize(image, coarse_triangles(), size[1], size[0])
    theirs = rasterize(image, canonical, size[1], size[0])
    both, either = ours.mask & theirs.mask, ours.mask | theirs.mask
    assert both.sum() / either.sum() > 0.995
    # Same surface up to the choice of quad diagonals (a non-planar quad's two diagonals differ
    # by a few pixels at this size): mean depth gap under 0.3% of the face width, 99% under 2%.
    depth_gap = np.abs(ours.depth[both] - theirs.depth[both])
    assert depth_gap.mean() < 0.003 * 800
    assert np.percentile(depth_gap, 99) < 0.02 * 800
    area = lambda t: trimesh.Trimesh(vertices, t, process=False).area  # noqa: E731
    assert area(coarse_triangles()) == pytest.approx(area(canonical), rel=0.02)


@pytest.fixture(scope="module")
def old_man(photo_paths):
    photo = load_photo(photo_paths["028"])
    landmarks = detect_landmarks(photo)
    masks = face_masks(landmarks, (photo.height, photo.width))
    return photo, landmarks, masks, pixel_surface(landmarks, masks, (photo.height, photo.width))


def test_coarse_mesh_faces_the_camera(old_man):
    _, landmarks, _, _ = old_man
    mesh = coarse_mesh(landmarks)
    assert mesh.vertices.shape == (478, 3) and mesh.triangles.shape == (898, 3)
    used = np.unique(mesh.triangles)
    assert np.mean(mesh.normals[used, 2] < 0) > 0.9  # toward the camera = negative z


def test_pixel_surface_is_full_resolution_smooth_and_masked(old_man):
    photo, landmarks, masks, surface = old_man
    assert surface.shape == (photo.height, photo.width)
    m = surface.mask
    assert m.sum() > 0.15 * m.size
    assert not (m & masks.eyes).any() and not (m & masks.mouth).any()
    assert np.isfinite(surface.depth[m]).all()
    assert np.allclose(np.linalg.norm(surface.normals[m], axis=1), 1.0, atol=1e-6)
    assert np.mean(surface.normals[m][:, 2] < 0) > 0.98
    # Smooth: neighbouring normals differ little (no facet edges from the 898 triangles).
    # Self-occlusion edges (the sides of the nose, the lips) are real depth steps: leave them out.
    n = surface.normals
    both = m[:, 1:] & m[:, :-1] & (np.abs(np.diff(np.nan_to_num(surface.depth), axis=1)) < 2.0)
    step = np.degrees(np.arccos(np.clip(np.sum(n[:, 1:] * n[:, :-1], axis=2)[both], -1, 1)))
    assert np.median(step) < 1.0 and np.percentile(step, 99) < 3.5  # degrees per pixel


def test_surface_reaches_the_hairline_and_keeps_the_oval_unchanged(old_man):
    """Deliverable 4: 028's forehead (bald up to white hair) is in the surface; the hair is not; the
    oval's pixels are the landmark surface's, bit for bit (the head wraps onto them)."""
    photo, landmarks, masks, surface = old_man
    beyond = skin_beyond_oval(photo.pixels, landmarks, masks)
    assert not (beyond & masks.face).any()
    extended = extended_surface(surface, landmarks, masks, beyond)
    inside = surface.mask
    assert (extended.mask >= inside).all()
    assert np.array_equal(extended.depth[inside], surface.depth[inside])
    assert np.array_equal(extended.normals[inside], surface.normals[inside])
    top = np.flatnonzero(masks.face.any(axis=1))[0]
    new_rows = np.flatnonzero((extended.mask & ~inside).any(axis=1))
    assert top - new_rows[0] > 0.08 * photo.height  # the forehead goes on well above the oval
    assert extended.mask[200, 500] and not inside[200, 500]  # bare forehead above the oval
    assert not extended.mask[133, 333] and not extended.mask[90, 500]  # white hair, background
    assert not (beyond & (masks.eyes | masks.mouth)).any()
    m = extended.mask
    assert np.isfinite(extended.depth[m]).all() and np.mean(extended.normals[m][:, 2] < 0) > 0.98
    # No crease along the oval: the normals of vertical neighbours across the seam differ by under
    # a degree (measured 0.57 at most; 41 with the carried depth alone, at the temples), and the
    # new skin's normals stay smooth.
    n, new = extended.normals, m & ~inside
    step = np.degrees(np.arccos(np.clip(np.sum(n[1:] * n[:-1], axis=2), -1, 1)))
    seam = m[1:] & m[:-1] & (new[1:] ^ new[:-1])
    pairs = m[1:] & m[:-1] & (new[1:] | new[:-1])
    assert seam.sum() > 300 and step[seam].max() < 1.0  # degrees per pixel
    assert pairs.sum() > 10000 and np.percentile(step[pairs], 99.9) < 4.0
    # and the depth's slope goes on across the seam (measured before the boundary slope: 0.25 px/px)
    cols = [c for c in range(300, 700, 10) if new[:, c].any() and inside[:, c].any()]
    jumps = []
    for c in cols:
        t = np.flatnonzero(inside[:, c])[0]
        if new[t - 3, c] and inside[t + 3, c]:
            jumps.append(abs((extended.depth[t - 3, c] - extended.depth[t - 1, c]) -
                             (extended.depth[t + 1, c] - extended.depth[t + 3, c])) / 2)
    assert len(jumps) > 20 and np.median(jumps) < 0.06


def test_grid_mesh_one_vertex_per_pixel(old_man):
    _, _, _, surface = old_man
    mesh = grid_mesh(surface, stride=1)
    assert mesh.n_vertices == surface.mask.sum()
    cols, rows = mesh.pixel.T
    assert surface.mask[rows, cols].all()
    assert np.array_equal(mesh.vertices[:, 0], cols) and np.array_equal(mesh.vertices[:, 1], rows)
    assert np.array_equal(mesh.vertices[:, 2], surface.depth[rows, cols])
    a, b, c = (mesh.vertices[mesh.triangles[:, k]] for k in range(3))
    assert (np.cross(b - a, c - a)[:, 2] < 0).all()  # every triangle faces the camera
    assert mesh.n_triangles > 1.9 * mesh.n_vertices
    coarser = grid_mesh(surface, stride=2)
    assert coarser.n_vertices == pytest.approx(mesh.n_vertices / 4, rel=0.05)
    assert (coarser.pixel % 2 == 0).all()


def test_depth_matches_ict_renders_within_5_percent(ict_model):
    """The reconstructed depth of random ICT faces after a similarity alignment."""
    from lifelike.testing.faces import depth_error_on_ict

    rng = np.random.default_rng(3)
    errors = [depth_error_on_ict(ict_model, rng) for _ in range(3)]
    print(f"mean depth error after similarity alignment: {100 * np.mean(errors):.2f}% of face size")
    assert max(errors) < 0.05
