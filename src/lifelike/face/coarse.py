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
from lifelike.vectors import unit_rows

__all__ = ["coarse_triangles", "coarse_mesh", "smooth_coarse_mesh", "extended_mesh", "pixel_surface", "extended_surface", "face_surfaces", "grid_mesh"]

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


def _boundary_loop(triangles: np.ndarray) -> np.ndarray:
    """The longest boundary loop (edges in one triangle only) of a disk mesh, as ordered vertices."""
    from lifelike.face.regions import contour_loops

    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return contour_loops(map(tuple, unique[counts == 1]))[0]


def _circular_mean(values: np.ndarray, width: int) -> np.ndarray:
    kernel = np.ones(2 * width + 1) / (2 * width + 1)
    padded = np.concatenate([values[-width:], values, values[:width]])
    return np.convolve(padded, kernel, mode="valid")


def extended_mesh(mesh: Mesh, landmarks: Landmarks, *, reach: float = 0.45, side_reach: float = 0.1, rings: int = 12,
                  max_slope: float = 5.0, depth: np.ndarray | None = None) -> Mesh:
    """The smooth face carried beyond the landmark oval: up the forehead and out to the ears.

    The landmark mesh stops at MediaPipe's face oval, a few centimetres above the brows, so the
    forehead lines of section 2.4 (the wrinkles an old face shows most) had no surface to live in.
    Rings of vertices are added outward from the mesh's boundary, along the boundary's outward
    normal in the image plane, out to ``reach`` x the face's width straight up and ``side_reach`` x it
    sideways (where the ears are), tapering to nothing at the jaw, which borders the neck. Along each outward line the
    depth continues the surface: ``z(s) = z0 + g s + c s^2 / 2`` with the slope ``g`` and curvature
    ``c`` measured on the surface over the last 10 % of the face width inside the boundary
    (smoothed around the loop; ``c`` held between a head's 1 / (1.2 width) and 1 / (0.35 width),
    bending away from the camera). A line stops where its slope reaches ``max_slope`` (the
    silhouette). The boundary vertices keep their normals, so the shading inside is unchanged and
    continuous across the seam. Which of the new pixels are skin is the caller's mask
    (:func:`lifelike.face.regions.skin_beyond_oval`).

    ``depth`` (h, w), optional, is the mesh's own raster (:func:`pixel_surface`'s), where the slope
    and curvature are read; None: rasterised here.

    Returns
    -------
    Mesh
        The input's vertices and triangles first (unchanged), then ``rings`` rings of vertices.
    """
    loop = _boundary_loop(mesh.triangles)
    xy, z = mesh.vertices[loop, :2], mesh.vertices[loop, 2]
    width = float(np.ptp(xy[:, 0])) or 1.0
    tangent = np.roll(xy, -2, axis=0) - np.roll(xy, 2, axis=0)
    outward = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    outward /= np.maximum(np.linalg.norm(outward, axis=1, keepdims=True), 1e-9)
    if np.sum(outward * (xy - xy.mean(axis=0))) < 0:
        outward = -outward
    h = 0.05 * width
    if depth is None:
        depth = surface_from_mesh(mesh, (int(np.ceil(xy[:, 1].max())) + 2, int(np.ceil(xy[:, 0].max())) + 2)).depth
    z1, z2 = (_sample_depth(depth, xy - k * h * outward) for k in (1, 2))
    z0 = _sample_depth(depth, xy - 0.2 * h * outward)  # the slope at the boundary itself: no crease
    ok = np.isfinite(z0) & np.isfinite(z1) & np.isfinite(z2)
    slope = np.where(ok, (z - np.nan_to_num(z0)) / (0.2 * h), 0.0)
    curve = np.where(ok, (z - 2 * np.nan_to_num(z1) + np.nan_to_num(z2)) / h**2, 0.0)
    slope = np.clip(_circular_mean(slope, max(1, len(loop) // 48)), 0.0, max_slope)
    curve = np.clip(_circular_mean(curve, max(1, len(loop) // 12)), 1.0 / (1.2 * width), 1.0 / (0.35 * width))
    # How far each line may go: the face's upper half and its sides, not the jaw.
    points = landmarks.points[:, :2]
    up = points[10] - points[152]
    up /= max(np.linalg.norm(up), 1e-9)
    elevation = ((xy - points[1]) @ up) / np.maximum(np.linalg.norm(xy - points[1], axis=1), 1e-9)
    rise = np.clip(outward @ up, 0.0, 1.0)
    length = width * (side_reach + (reach - side_reach) * rise) * np.clip((elevation + 0.35) / 0.35, 0.0, 1.0)
    length = np.minimum(length, (max_slope - slope) / curve)
    s = length[None, :] * (np.arange(1, rings + 1)[:, None] / rings)  # (rings, n)
    ring_xy = xy[None] + s[..., None] * outward[None]
    ring_z = z[None] + slope[None] * s + 0.5 * curve[None] * s**2
    new = np.concatenate([ring_xy, ring_z[..., None]], axis=2).reshape(-1, 3)
    n0, n = mesh.n_vertices, len(loop)
    ids = np.vstack([loop[None], n0 + np.arange(rings * n).reshape(rings, n)])
    a, b = ids[:-1], np.roll(ids[:-1], -1, axis=1)
    c, d = ids[1:], np.roll(ids[1:], -1, axis=1)
    strip = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    vertices = np.vstack([mesh.vertices, new])
    e1, e2 = vertices[strip[:, 1]] - vertices[strip[:, 0]], vertices[strip[:, 2]] - vertices[strip[:, 0]]
    facing = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    strip = strip[np.abs(facing) > 1e-6]
    facing = facing[np.abs(facing) > 1e-6]
    # Orient the strip like the face (normals toward the camera).
    f0 = mesh.triangles[0]
    inside = np.cross(vertices[f0[1]] - vertices[f0[0]], vertices[f0[2]] - vertices[f0[0]])[2]
    strip[np.sign(facing) != np.sign(inside)] = strip[np.sign(facing) != np.sign(inside)][:, ::-1]
    triangles = np.vstack([mesh.triangles, strip])
    normals = vertex_normals(vertices, triangles)
    normals[:n0] = mesh.normals if mesh.normals is not None else vertex_normals(mesh.vertices, mesh.triangles)
    return Mesh(vertices=vertices, triangles=triangles, normals=normals)


def _sample_depth(depth: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear depth at ``xy`` (NaN where a corner is off the surface or off the image): a
    nearest-pixel sample's half-pixel error, divided by the 5 % baseline, rippled the rings."""
    from scipy.ndimage import map_coordinates

    return map_coordinates(depth, [xy[:, 1], xy[:, 0]], order=1, mode="constant", cval=np.nan)


def pixel_surface(
    landmarks: Landmarks, masks: FaceMasks, shape: tuple[int, int], *, subdivisions: int = 2
) -> PixelSurface:
    """Rasterise the smooth coarse face at full resolution: one depth and normal per pixel.

    Parameters
    ----------
    landmarks : Landmarks
    masks : FaceMasks
        ``masks.face`` restricts the surface to the face region.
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


def extended_surface(oval: PixelSurface, landmarks: Landmarks, masks: FaceMasks, beyond: np.ndarray, *,
                     subdivisions: int = 2) -> PixelSurface:
    """The face surface carried beyond the landmark oval: the forehead up to the hairline and the
    cheeks toward the ears (section 2.4's region), by :func:`extended_mesh`.

    The oval's pixels are ``oval``'s, copied (depth, normals, mask: the head wraps onto that part
    alone and reads it unchanged); the new part is ``beyond`` (skin, from
    :func:`lifelike.face.regions.skin_beyond_oval`) covered by the extended mesh and not by
    ``oval``, its depth smoothed by :func:`_smooth_strip`. ``mask & ~oval.mask`` flags it.

    Parameters
    ----------
    oval : PixelSurface
        :func:`pixel_surface` of the same landmarks and subdivisions.
    beyond : (h, w) bool

    Returns
    -------
    PixelSurface
        ``mask`` = ``oval.mask`` or the new part; equal to ``oval`` when ``beyond`` is empty.
    """
    if not np.any(beyond):
        return oval
    smooth = smooth_coarse_mesh(landmarks, subdivisions=subdivisions)
    extended = extended_mesh(smooth, landmarks, depth=oval.depth)
    rings = Mesh(vertices=extended.vertices, triangles=extended.triangles[smooth.n_triangles:], normals=extended.normals)
    strip = surface_from_mesh(rings, oval.shape, region=(masks.face | beyond) & ~oval.mask)
    new = strip.mask
    surface = PixelSurface(depth=np.where(new, strip.depth, oval.depth),
                           normals=np.where(new[..., None], strip.normals, oval.normals), mask=oval.mask | new)
    return _smooth_strip(surface, new)


def face_surfaces(photo_pixels: np.ndarray, landmarks: Landmarks, masks: FaceMasks, *,
                  subdivisions: int = 2) -> tuple[PixelSurface, PixelSurface]:
    """``(the landmark oval's surface, the face's)``: :func:`pixel_surface`, and :func:`extended_surface`
    over the skin beyond the oval (:func:`lifelike.face.regions.skin_beyond_oval`)."""
    from lifelike.face.regions import skin_beyond_oval

    oval = pixel_surface(landmarks, masks, masks.face.shape, subdivisions=subdivisions)
    beyond = skin_beyond_oval(photo_pixels, landmarks, masks)
    return oval, extended_surface(oval, landmarks, masks, beyond, subdivisions=subdivisions)


def _smooth_strip(surface: PixelSurface, strip: np.ndarray, *, sigma_fraction: float = 0.02) -> PixelSurface:
    """The depth of the rings' pixels (``strip``) smoothed: the rings' triangles are flat facets tens
    of pixels long, which a render of the grid mesh showed.

    Each strip pixel takes the Gaussian-weighted mean (``sigma_fraction`` x the surface's width) of
    its neighbours' depths carried to it along their own slopes (``z_i + g_i . (x - x_i)``, the
    slopes from the surface's smooth normals), so the mean has no bias where the surface tilts and
    its support is one-sided (the outer edge). Within two sigmas of the seam it fades from the tangent
    plane of the nearest landmark-mesh pixel (no step in depth or slope there), not from the rings'
    own depth (their facets showed as a saw-tooth of shading along the seam). The strip's normals are
    then its depth's (one-sided differences at the seam); the landmark mesh's pixels stay as they are.
    """
    import cv2
    from scipy.ndimage import distance_transform_edt

    strip = strip & surface.mask
    if not strip.any():
        return surface
    cols = np.flatnonzero(surface.mask.any(axis=0))
    sigma = max(1.0, sigma_fraction * (cols[-1] - cols[0] + 1))
    # the strip's box, grown by the blur's support: the rest of the photo does not take part
    pad = int(np.ceil(4 * sigma))
    r, c = np.nonzero(strip)
    box = (slice(max(r.min() - pad, 0), r.max() + pad + 1), slice(max(c.min() - pad, 0), c.max() + pad + 1))
    mask, normals = surface.mask[box], surface.normals[box]
    nz = np.minimum(normals[..., 2], -0.05)
    gx, gy = np.where(mask, -normals[..., 0] / nz, 0.0), np.where(mask, -normals[..., 1] / nz, 0.0)
    rows_i, cols_i = np.indices(mask.shape, dtype=np.float64)
    z = np.where(mask, np.nan_to_num(surface.depth[box]), 0.0)
    blur = lambda a: cv2.GaussianBlur(np.where(mask, a, 0.0), (0, 0), sigma)  # noqa: E731
    weight = np.maximum(blur(np.ones_like(z)), 1e-9)
    # sum_i w_i (z_i - g_i . x_i) + x . sum_i w_i g_i, over sum_i w_i
    carried = (blur(z - gx * cols_i - gy * rows_i) + cols_i * blur(gx) + rows_i * blur(gy)) / weight
    # within two sigmas of the seam, the gap to the tangent plane of the nearest landmark-mesh pixel
    # fades out: the carried mean is biased where the surface bends (0.4 px at the temples)
    distance, (ri, ci) = distance_transform_edt(~(mask & ~strip[box]), return_indices=True)
    tangent = z[ri, ci] + gx[ri, ci] * (cols_i - ci) + gy[ri, ci] * (rows_i - ri)
    fade = np.clip(1.0 - distance / (2.0 * sigma), 0.0, 1.0)
    depth = surface.depth.copy()
    depth[box] = np.where(strip[box], carried + fade * (tangent - carried), depth[box])
    # the strip's normals from its own smoothed depth: the rings' vertex normals turned faster than
    # the depth does, a step of shading along the seam under a grazing light
    # one-sided at the seam (the oval's depth is not the strip's), across it where the strip is one pixel thin
    p, q = (np.where(np.isfinite(a), a, np.nan_to_num(b)) for a, b in
            zip(_depth_gradients(depth[box], strip[box]), _depth_gradients(depth[box], mask)))
    own = unit_rows(np.stack([p, q, -np.ones_like(p)], axis=-1))
    near = unit_rows(own + fade[..., None] * (normals[ri, ci] - own))  # the nearest oval normal at the seam
    normals = surface.normals.copy()
    normals[box] = np.where(strip[box][..., None], near, normals[box])
    return PixelSurface(depth=depth, normals=normals, mask=surface.mask)


def _depth_gradients(depth: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(dz/dx, dz/dy)`` by central differences on ``mask``, one-sided at its edge (NaN where neither side is)."""
    z = np.where(mask, depth, np.nan)
    pad = np.pad(z, 1, constant_values=np.nan)

    def along(before, after):
        out = 0.5 * (after - before)
        out = np.where(np.isfinite(out), out, after - z)
        return np.where(np.isfinite(out), out, z - before)

    return along(pad[1:-1, :-2], pad[1:-1, 2:]), along(pad[:-2, 1:-1], pad[2:, 1:-1])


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
