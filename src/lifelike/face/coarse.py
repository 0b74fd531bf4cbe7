"""The coarse face (478 landmarks triangulated) and the pixel-aligned dense surface.

Section 2.3 of the thesis starts from a coarse reconstruction and needs "any method that
preserves a direct vertex-pixel relation". Here the coarse face is the MediaPipe landmark mesh and
the vertex-pixel relation is made explicit: the coarse mesh is Loop-subdivided (so shading shows
no facet edges), rasterised at the photo's *full* resolution into a depth and a normal per pixel
(:class:`~lifelike.types.PixelSurface`), and :func:`grid_mesh` turns that into a triangulated grid
with one vertex per pixel. Working at full resolution, not at a network's crop size, is the point
(the thesis's stated problem with VRN).

The triangulation comes from what the mediapipe wheel ships: its ``FACEMESH_TESSELATION`` edge
list. Embedded in the plane by Tutte's barycentric method (face oval on a circle), that graph has
no crossing edges, so its faces can be read off the embedding: 852 triangles plus three holes (the
eyes and the mouth), which are closed by minimum-diagonal triangulations. The result is a manifold
disk of 898 triangles over the 468 mesh landmarks, like MediaPipe's canonical mesh (the 10 iris
points are not part of it).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from lifelike.render.raster import rasterize, interpolate, vertex_normals
from lifelike.types import FaceMasks, Landmarks, Mesh, PixelSurface

__all__ = ["coarse_triangles", "coarse_mesh", "smooth_coarse_mesh", "pixel_surface", "grid_mesh"]

_N_MESH_POINTS = 468


@lru_cache(maxsize=1)
def coarse_triangles() -> np.ndarray:
    """The 898-triangle manifold triangulation of the 468 MediaPipe mesh landmarks.

    Returns
    -------
    (898, 3) int64
        Counter-clockwise in the Tutte layout; :func:`coarse_mesh` orients them for a face.
    """
    from lifelike.face.landmarks import _quiet_mediapipe
    from lifelike.face.regions import contour_loops

    face_mesh = _quiet_mediapipe().solutions.face_mesh
    edges = np.array(sorted({tuple(sorted(e)) for e in face_mesh.FACEMESH_TESSELATION}), dtype=np.int64)
    oval = contour_loops(face_mesh.FACEMESH_FACE_OVAL)[0]
    layout = _tutte_layout(edges, oval, _N_MESH_POINTS)
    faces = _planar_faces(edges, layout, _N_MESH_POINTS)
    triangles = []
    for face in faces:
        if len(face) == 3:
            triangles.append(face)
        elif len(face) < len(oval):  # the eye and mouth holes (the outer face is the oval)
            triangles.extend(_min_diagonal_triangulation(np.array(face), layout))
    triangles = np.array(triangles, dtype=np.int64)
    # All counter-clockwise in the layout: one consistent orientation.
    a, b, c = (layout[triangles[:, k]] for k in range(3))
    signed = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    triangles[signed < 0] = triangles[signed < 0][:, ::-1]
    return triangles


def _tutte_layout(edges: np.ndarray, boundary: np.ndarray, n: int) -> np.ndarray:
    """Tutte embedding: boundary on the unit circle, every other vertex at its neighbours' mean."""
    adjacency = sp.coo_matrix(
        (np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])), shape=(n, n)
    ).tocsr()
    laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()
    angles = np.linspace(0.0, 2.0 * np.pi, len(boundary), endpoint=False)
    layout = np.zeros((n, 2))
    layout[boundary] = np.c_[np.cos(angles), np.sin(angles)]
    inner = np.setdiff1d(np.arange(n), boundary)
    rhs = -(laplacian[inner][:, boundary] @ layout[boundary])
    layout[inner] = spl.spsolve(laplacian[inner][:, inner].tocsc(), rhs)
    return layout


def _planar_faces(edges: np.ndarray, layout: np.ndarray, n: int) -> list[list[int]]:
    """Faces of a crossing-free straight-line embedding, by walking its rotation system."""
    neighbours: list[list[int]] = [[] for _ in range(n)]
    for u, v in edges:
        neighbours[u].append(int(v))
        neighbours[v].append(int(u))
    rotation = []
    for u in range(n):
        vs = np.array(neighbours[u])
        theta = np.arctan2(layout[vs, 1] - layout[u, 1], layout[vs, 0] - layout[u, 0])
        rotation.append([int(v) for v in vs[np.argsort(theta)]])
    position = [{v: k for k, v in enumerate(r)} for r in rotation]
    used, faces = set(), []
    for u, v in [(int(a), int(b)) for a, b in edges] + [(int(b), int(a)) for a, b in edges]:
        if (u, v) in used:
            continue
        face, step = [], (u, v)
        while step not in used:
            used.add(step)
            face.append(step[0])
            a, b = step
            around = rotation[b]
            step = (b, around[(position[b][a] - 1) % len(around)])
        faces.append(face)
    return faces


def _min_diagonal_triangulation(polygon: np.ndarray, layout: np.ndarray) -> list[list[int]]:
    """Triangulate a convex polygon minimising total diagonal length (O(k^3) dynamic program)."""
    k = len(polygon)
    points = layout[polygon]
    dist = np.linalg.norm(points[:, None] - points[None], axis=2)
    cost = np.zeros((k, k))
    split = np.zeros((k, k), dtype=int)
    for gap in range(2, k):
        for i in range(k - gap):
            j = i + gap
            best, arg = np.inf, -1
            for m in range(i + 1, j):
                value = cost[i, m] + cost[m, j] + (dist[i, m] if m - i > 1 else 0) + (dist[m, j] if j - m > 1 else 0)
                if value < best:
                    best, arg = value, m
            cost[i, j], split[i, j] = best, arg
    triangles, stack = [], [(0, k - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        m = split[i, j]
        triangles.append([int(polygon[i]), int(polygon[m]), int(polygon[j])])
        stack += [(i, m), (m, j)]
    return triangles


def coarse_mesh(landmarks: Landmarks) -> Mesh:
    """The 468 mesh landmarks (plus the 10 iris points, unconnected) as the coarse 3D face.

    Depth is in the same pixel units as x and y (image space). Triangles are oriented so that
    their normals point toward the camera (negative z).

    Returns
    -------
    Mesh
        ``vertices`` (478, 3), ``triangles`` (898, 3), ``normals`` (478, 3).
    """
    vertices = np.asarray(landmarks.points, dtype=np.float64)
    triangles = coarse_triangles().copy()
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    facing = np.cross(b - a, c - a)[:, 2]
    if np.sum(facing < 0) < np.sum(facing > 0):  # majority vote: the photo shows the front
        triangles = triangles[:, ::-1].copy()
    return Mesh(vertices=vertices, triangles=triangles, normals=vertex_normals(vertices, triangles))


def smooth_coarse_mesh(landmarks: Landmarks, *, subdivisions: int = 2) -> Mesh:
    """Loop-subdivided coarse mesh: a smooth surface whose shading shows no facet edges."""
    from trimesh.remesh import subdivide_loop

    coarse = coarse_mesh(landmarks)
    used = np.unique(coarse.triangles)
    remap = np.full(coarse.n_vertices, -1)
    remap[used] = np.arange(len(used))
    vertices, triangles = coarse.vertices[used], remap[coarse.triangles]
    if subdivisions > 0:
        vertices, triangles = subdivide_loop(vertices, triangles, iterations=subdivisions)
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    return Mesh(vertices=vertices, triangles=triangles, normals=vertex_normals(vertices, triangles))


def pixel_surface(
    landmarks: Landmarks, masks: FaceMasks, shape: tuple[int, int], *, subdivisions: int = 2
) -> PixelSurface:
    """Rasterise the smooth coarse face at full resolution: one depth and normal per pixel.

    Parameters
    ----------
    landmarks : Landmarks
    masks : FaceMasks
        Only ``masks.face`` is used: the surface's ``mask`` is it intersected with the coverage.
    shape : (int, int)
        ``(height, width)`` of the photo.
    subdivisions : int, optional
        Loop subdivision levels of the coarse mesh before rasterising.

    Returns
    -------
    PixelSurface
    """
    smooth = smooth_coarse_mesh(landmarks, subdivisions=subdivisions)
    return surface_from_mesh(smooth, shape, region=masks.face)


def surface_from_mesh(mesh: Mesh, shape: tuple[int, int], *, region: np.ndarray | None = None) -> PixelSurface:
    """Rasterise any image-space mesh into a :class:`PixelSurface` (orthographic camera).

    Normals are the mesh's vertex normals interpolated and renormalised, so a smooth mesh gives
    smooth shading; ``region`` (h, w) bool restricts the mask (default: all covered pixels).
    """
    height, width = shape
    fragments = rasterize(mesh.vertices, mesh.triangles, width, height)
    covered = fragments.mask
    normals_at_vertices = mesh.normals if mesh.normals is not None else vertex_normals(mesh.vertices, mesh.triangles)
    normals = interpolate(fragments, normals_at_vertices)
    length = np.linalg.norm(normals, axis=2, keepdims=True)
    normals = np.where(length > 1e-12, normals / np.maximum(length, 1e-12), 0.0)
    depth = np.where(covered, fragments.depth, np.nan)
    mask = covered if region is None else covered & region
    return PixelSurface(depth=depth, normals=normals, mask=mask)


def grid_mesh(surface: PixelSurface, *, stride: int = 1) -> Mesh:
    """Triangulated grid over the surface's mask, one vertex per ``stride`` pixels.

    Each vertex sits on its pixel centre (``Mesh.pixel``), at the surface depth, with the
    surface normal; UVs are the pixel coordinates normalised to [0, 1] (v up), so the photo is
    the texture. Each 2x2 block of valid vertices gives two triangles facing the camera.

    Returns
    -------
    Mesh
        With ``pixel`` (n, 2) int64 ``(col, row)``.
    """
    if stride < 1:
        raise ValueError("stride must be >= 1")
    height, width = surface.shape
    rows = np.arange(0, height, stride)
    cols = np.arange(0, width, stride)
    mask = surface.mask
    if stride > 1:
        # A vertex stands for its whole stride x stride block: it is valid only if the block is,
        # so a grid step can never jump over a thin gap in the mask (the cut between the lips).
        import cv2

        kernel = np.ones((stride, stride), np.uint8)
        mask = cv2.erode(mask.astype(np.uint8), kernel, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT,
                         borderValue=0).astype(bool)
    valid = mask[np.ix_(rows, cols)]
    index = np.full(valid.shape, -1, dtype=np.int64)
    index[valid] = np.arange(int(valid.sum()))
    rr, cc = np.nonzero(valid)
    pixel_rows, pixel_cols = rows[rr], cols[cc]
    vertices = np.column_stack([pixel_cols, pixel_rows, surface.depth[pixel_rows, pixel_cols]]).astype(np.float64)
    normals = surface.normals[pixel_rows, pixel_cols].astype(np.float64)

    top_left, top_right = index[:-1, :-1], index[:-1, 1:]
    bottom_left, bottom_right = index[1:, :-1], index[1:, 1:]
    # Counter-clockwise as displayed (y down) = normals toward the camera: tl -> bl -> br, tl -> br -> tr.
    first = np.stack([top_left, bottom_left, bottom_right], axis=-1).reshape(-1, 3)
    second = np.stack([top_left, bottom_right, top_right], axis=-1).reshape(-1, 3)
    triangles = np.concatenate([first[(first >= 0).all(axis=1)], second[(second >= 0).all(axis=1)]])
    # Keep the grid's row-major order: triangles sorted by their first vertex, then the pair.
    triangles = triangles[np.lexsort((triangles[:, 1], triangles[:, 0]))]
    uv = np.column_stack([(pixel_cols + 0.5) / width, 1.0 - (pixel_rows + 0.5) / height])
    pixel = np.column_stack([pixel_cols, pixel_rows]).astype(np.int64)
    return Mesh(vertices=vertices, triangles=triangles, normals=normals, uv=uv, pixel=pixel)
