"""A fixed refinement of the template's face skin, so the head's geometry carries the skin detail.

The baked displacement map (:func:`lifelike.head.bake.bake_maps`, chapter 2's detailed surface
``D`` seen along the wrapped head's normals) holds wrinkles and folds a few pixels wide; the
template's ~4.5 k skin vertices are 11-14 px apart on a 1 MP photo's face, too coarse to hold them.
:func:`refine_triangles` splits the face region's triangles by edge midpoints (one level: 1 -> 4)
and closes the region's border without cracks (a triangle outside with one or two split edges is
cut into two or three: red-green refinement), once, from the template alone: every person gets the
same vertex order, triangles and UVs. The first ``N`` vertices are the template's; each new one is
the mean of two parents, so anything per vertex (positions, UVs, the 59 blendshape deltas) is
carried by one sparse matrix (:attr:`Refinement.weights`). :func:`refine_wrap` then moves every
skin vertex along its normal by the part of the map finer than the template's spacing
(:func:`finer_than`), faded beside unmeasured texels (:func:`faded`) and held back where it would
fold or stretch a triangle (:func:`limit_offsets`); the normal map is baked again on the result
(:func:`rebased_normal_map`) and the displacement map keeps what the vertices do not hold
(:func:`residual_map`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import map_coordinates

from lifelike.head.template import HeadTemplate
from lifelike.head.wrap import WrapResult
from lifelike.render.raster import vertex_normals
from lifelike.types import Mesh
from lifelike.vectors import unit_rows

__all__ = ["Refinement", "refine_triangles", "face_region", "displace", "vertex_offsets", "limit_offsets", "stretch", "sample_map",
           "refined_template", "refine_wrap", "skin_normals", "faded", "uv_spacing", "refined_samples",
           "rebased_normal_map", "residual_map", "finer_than"]

logger = logging.getLogger(__name__)

_RED = ((0, 3, 5), (1, 4, 3), (2, 5, 4), (3, 4, 5))  # corners 0-2, midpoints 3 (01), 4 (12), 5 (20)


@dataclass(frozen=True)
class Refinement:
    """A refined triangle mesh as a function of the coarse one.

    Attributes
    ----------
    weights : (n, N) scipy.sparse.csr_matrix
        Each refined vertex as an affine mix of the ``N`` coarse ones (rows sum to 1; the first
        ``N`` rows are the identity).
    triangles : (m, 3) int64
        The refined triangles (the coarse orientation kept).
    parent : (m,) int64
        The coarse triangle each refined one lies in.
    corners : (m, 3, 3) float64
        Barycentrics of each refined triangle's corners in its parent.
    weld : (n,) int64
        Welded vertex per refined vertex (copies along UV seams share one).
    n_welded : int
    levels : int
    """

    weights: sp.csr_matrix
    triangles: np.ndarray
    parent: np.ndarray
    corners: np.ndarray
    weld: np.ndarray
    n_welded: int
    levels: int

    @property
    def n_vertices(self) -> int:
        return self.weights.shape[0]

    def interpolate(self, values: np.ndarray, axis: int = 0) -> np.ndarray:
        """``values`` with its ``N`` coarse vertices along ``axis`` carried to the refined ones
        (``(K, N, 3)`` blendshape deltas with ``axis=1``); the dtype is kept."""
        moved = np.moveaxis(np.asarray(values), axis, 0)
        flat = moved.reshape(moved.shape[0], -1)
        out = np.asarray(self.weights @ flat.astype(np.float64)).astype(moved.dtype, copy=False)
        return np.moveaxis(out.reshape((self.n_vertices,) + moved.shape[1:]), 0, axis)

    def locate(self, triangle: np.ndarray, barycentric: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The refined triangle ``(k,)`` and barycentrics ``(k, 3)`` of points given on coarse
        ``triangle (k,)`` with ``barycentric (k, 3)`` (the child whose smallest barycentric is largest)."""
        triangle = np.asarray(triangle, np.int64)
        order = np.argsort(self.parent, kind="stable")
        count = np.bincount(self.parent, minlength=int(self.parent.max()) + 1)
        start = np.concatenate([[0], np.cumsum(count)[:-1]])
        width = int(count.max())
        slot = start[triangle][:, None] + np.arange(width)
        valid = np.arange(width) < count[triangle][:, None]
        children = np.where(valid, order[np.minimum(slot, len(order) - 1)], 0)
        # b = C^T beta for a child whose corners' barycentrics are the rows of C
        inverse = np.linalg.inv(np.transpose(self.corners, (0, 2, 1)))
        local = (inverse[children] @ np.asarray(barycentric, np.float64)[:, None, :, None])[..., 0]
        score = np.where(valid, local.min(axis=2), -np.inf)
        best = np.argmax(score, axis=1)
        rows = np.arange(len(triangle))
        return children[rows, best], local[rows, best]


def _edge_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    return np.minimum(a, b) * np.int64(n) + np.maximum(a, b)


def _one_level(tris, weld, region, positions, parent, corners):
    """Split every edge of the ``region`` triangles at its midpoint and close the border (one level)."""
    n, n_weld = len(weld), int(weld.max()) + 1
    e = np.stack([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]], axis=1)  # (m, 3, 2)
    welded_keys = _edge_keys(weld[e[..., 0]], weld[e[..., 1]], n_weld)
    split = np.isin(welded_keys, np.unique(welded_keys[region]))
    # one new vertex per split (vertex, vertex) pair; seam copies of one edge share a welded id
    own = _edge_keys(e[..., 0], e[..., 1], n)
    pairs, inverse = np.unique(own[split], return_inverse=True)
    mid = np.full(e.shape[:2], -1, np.int64)
    mid[split] = n + inverse.ravel()
    first = np.zeros(len(pairs), np.int64)
    first[inverse.ravel()] = np.flatnonzero(split.ravel())
    ends = e.reshape(-1, 2)[first]
    new_weld = np.unique(welded_keys[split], return_inverse=True)[1].ravel()
    weld_of_new = np.zeros(len(pairs), np.int64)
    weld_of_new[inverse.ravel()] = new_weld
    weights = sp.vstack([sp.identity(n, format="csr"), sp.csr_matrix(
        (np.full(2 * len(pairs), 0.5), (np.repeat(np.arange(len(pairs)), 2), ends.ravel())), shape=(len(pairs), n))])
    pos = np.concatenate([positions, positions[ends].mean(axis=1)])
    out_t, out_p, out_c = _children(tris, mid, split, pos, parent, corners)
    return (weights.tocsr(), out_t, out_p, out_c, np.concatenate([weld, n_weld + weld_of_new]), pos)


def _children(tris, mid, split, pos, parent, corners):
    """Red (3 splits), green (1) and two-split children of every triangle, with their corners'
    barycentrics in the coarse parent."""
    six = np.concatenate([tris, mid], axis=1)  # (m, 6): corners 0-2, midpoints 3-5 (-1: not split)
    bary6 = np.concatenate([corners, 0.5 * (corners[:, [0, 1, 2]] + corners[:, [1, 2, 0]])], axis=1)  # (m, 6, 3)
    count = split.sum(axis=1)
    out_t, out_p, out_c = [], [], []

    def emit(rows, local):
        for pattern in local:
            pattern = np.asarray(pattern)
            idx = np.take_along_axis(six[rows], pattern, axis=1) if pattern.ndim == 2 else six[rows][:, pattern]
            cb = (np.take_along_axis(bary6[rows], pattern[..., None], axis=1) if pattern.ndim == 2
                  else bary6[rows][:, pattern])
            out_t.append(idx)
            out_p.append(parent[rows])
            out_c.append(cb)

    emit(np.flatnonzero(count == 0), [(0, 1, 2)])
    emit(np.flatnonzero(count == 3), _RED)
    rot = np.argmax(split, axis=1)  # one split: its edge; two: the edge after the unsplit one
    rot = np.where(count == 2, (np.argmin(split, axis=1) + 1) % 3, rot)
    corner = (rot[:, None] + np.arange(3)) % 3  # the triangle turned so that edge 0 (and 1) is split
    midpt = 3 + corner
    rows = np.flatnonzero(count == 1)
    c, m = corner[rows], midpt[rows]
    emit(rows, [np.stack([c[:, 0], m[:, 0], c[:, 2]], 1), np.stack([m[:, 0], c[:, 1], c[:, 2]], 1)])
    rows = np.flatnonzero(count == 2)
    c, m = corner[rows], midpt[rows]
    emit(rows, [np.stack([m[:, 0], c[:, 1], m[:, 1]], 1)])
    # the quad (c0, m01, m12, c2) split by its shorter diagonal
    p = np.take_along_axis(six[rows], np.stack([c[:, 0], m[:, 0], m[:, 1], c[:, 2]], 1), axis=1)
    short = np.linalg.norm(pos[p[:, 0]] - pos[p[:, 2]], axis=1) <= np.linalg.norm(pos[p[:, 1]] - pos[p[:, 3]], axis=1)
    a = np.where(short[:, None], np.stack([c[:, 0], m[:, 0], m[:, 1]], 1), np.stack([c[:, 0], m[:, 0], c[:, 2]], 1))
    b = np.where(short[:, None], np.stack([c[:, 0], m[:, 1], c[:, 2]], 1), np.stack([m[:, 0], m[:, 1], c[:, 2]], 1))
    emit(rows, [a, b])
    return np.concatenate(out_t), np.concatenate(out_p), np.concatenate(out_c)


def refine_triangles(positions: np.ndarray, triangles: np.ndarray, weld: np.ndarray, region: np.ndarray,
                     levels: int = 1) -> Refinement:
    """Midpoint refinement of the ``region`` triangles, ``levels`` times, crack-free at its border.

    Parameters
    ----------
    positions : (N, 3) float
        Vertices (the shorter diagonal of a two-split triangle is chosen on them).
    triangles : (M, 3) int
    weld : (N,) int
        Welded vertex per vertex: an edge is split on both sides of a UV seam.
    region : (M,) bool
        Triangles to refine; level ``k + 1`` refines the children of level ``k``'s region
        triangles that were split into four.
    levels : int
        0 gives the coarse mesh back.
    """
    if levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    tris = np.asarray(triangles, np.int64)
    weld = np.asarray(weld, np.int64)
    pos = np.asarray(positions, np.float64)
    parent = np.arange(len(tris))
    corners = np.repeat(np.eye(3)[None], len(tris), axis=0)
    total = sp.identity(len(pos), format="csr")
    inside = np.asarray(region, bool)
    for _ in range(levels):
        w, tris, new_parent, corners, weld, pos = _one_level(tris, weld, inside, pos, np.arange(len(tris)), corners)
        inside = inside[new_parent] & _is_red_child(new_parent)
        parent = parent[new_parent]
        total = (w @ total).tocsr()
    return Refinement(total, tris, parent, corners, weld, int(weld.max()) + 1, levels)


def _is_red_child(parent: np.ndarray) -> np.ndarray:
    """(m,) bool: children of a triangle split into four."""
    return np.bincount(parent, minlength=parent.max() + 1)[parent] == 4


def face_region(vertices_yup: np.ndarray, triangles: np.ndarray, landmarks: np.ndarray,
                min_facing: float = 0.2, forehead: float = 0.6) -> np.ndarray:
    """(M,) bool: triangles of the template's face, where a photo's detailed surface reaches.

    In the template's frontal view (Y up, face toward +Z): inside the jaw line (iBUG 0-16) closed
    above by the same line mirrored about the eye corners' height and shortened to ``forehead``
    of its drop (the forehead up to about the hairline), facing the camera by at least
    ``min_facing`` (the cosine of the normal with +Z).
    """
    jaw = landmarks[:17, :2]
    eye_y = landmarks[[36, 39, 42, 45], 1].mean()
    top = np.column_stack([jaw[::-1, 0], eye_y + forehead * (eye_y - jaw[::-1, 1])])
    polygon = np.concatenate([jaw, top]).astype(np.float64)
    v = vertices_yup[triangles]
    centre = v.mean(axis=1)[:, :2]
    normal = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    facing = unit_rows(normal)[:, 2] >= min_facing
    inside = np.zeros(len(centre), bool)  # even-odd rule: crossings of a ray toward +x
    for (x1, y1), (x2, y2) in zip(polygon, np.roll(polygon, -1, axis=0)):
        if y1 == y2:
            continue
        across = (y1 > centre[:, 1]) != (y2 > centre[:, 1])
        inside ^= across & (centre[:, 0] < x1 + (x2 - x1) * (centre[:, 1] - y1) / (y2 - y1))
    return facing & inside


def sample_map(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(n,) bilinear samples of a square map (row 0 at ``v = 1``) at ``uv (n, 2)``."""
    size = image.shape[0]
    return map_coordinates(image, [(1.0 - uv[:, 1]) * size - 0.5, uv[:, 0] * size - 0.5], order=1, mode="nearest")


def vertex_offsets(uv: np.ndarray, weld: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """(n,) the map sampled at each vertex's ``uv``; the copies of a vertex split along a UV seam
    read different texels and each welded vertex takes their mean, so the seam stays closed."""
    d = sample_map(displacement, uv)
    n_weld = int(weld.max()) + 1
    mean = np.bincount(weld, d, n_weld) / np.maximum(np.bincount(weld, minlength=n_weld), 1)
    return mean[weld]


def displace(vertices: np.ndarray, normals: np.ndarray, uv: np.ndarray, weld: np.ndarray,
             displacement: np.ndarray) -> np.ndarray:
    """(n, 3) ``vertices`` moved along their unit ``normals`` by the map at their ``uv``
    (:func:`vertex_offsets`)."""
    return vertices + vertex_offsets(uv, weld, displacement)[:, None] * normals


def _face_normals(vertices: np.ndarray, tri: np.ndarray) -> np.ndarray:
    return unit_rows(np.cross(vertices[tri[:, 1]] - vertices[tri[:, 0]], vertices[tri[:, 2]] - vertices[tri[:, 0]]))


def _plane(v: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(m, 2, 2) each triangle's two edges in its own orthonormal in-plane frame (columns)."""
    e1, e2 = v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]]
    u = unit_rows(e1)
    w = np.cross(_face_normals(v, tri), u)
    out = np.zeros((len(tri), 2, 2))
    out[:, 0, 0] = np.einsum("ij,ij->i", e1, u)
    out[:, 0, 1] = np.einsum("ij,ij->i", e2, u)
    out[:, 1, 1] = np.einsum("ij,ij->i", e2, w)
    return out


def stretch(rest: np.ndarray, moved: np.ndarray, tri: np.ndarray, rest_plane: np.ndarray | None = None) -> np.ndarray:
    """(m,) ratio of the larger to the smaller singular value of each triangle's in-plane map
    ``rest -> moved`` (1: a similarity; the wrap's UV stretch)."""
    a = _plane(rest, tri) if rest_plane is None else rest_plane
    b = _plane(moved, tri)
    # a is upper triangular: its inverse in closed form, then the 2 x 2 singular values from the
    # Frobenius norm and the determinant
    inv = np.zeros_like(a)
    det_a = a[:, 0, 0] * a[:, 1, 1]
    safe = np.where(np.abs(det_a) > 1e-300, det_a, 1.0)
    inv[:, 0, 0], inv[:, 1, 1], inv[:, 0, 1] = a[:, 1, 1] / safe, a[:, 0, 0] / safe, -a[:, 0, 1] / safe
    m = b @ inv
    frob = np.einsum("kij,kij->k", m, m)
    det = np.abs(m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0])
    root = np.sqrt(np.maximum(frob ** 2 - 4 * det ** 2, 0.0))
    big, small = np.sqrt((frob + root) / 2), np.sqrt(np.maximum(frob - root, 0.0) / 2)
    return np.where(np.abs(det_a) > 1e-300, big / np.maximum(small, 1e-12), 1.0)


def limit_offsets(offsets: np.ndarray, shapes, triangles, weld: np.ndarray, rest: np.ndarray,
                  max_turn: float = 45.0, max_stretch: float = 2.0, halvings: int = 8) -> np.ndarray:
    """``offsets`` halved (after ``halvings`` rounds: zeroed) at the corners of every triangle they
    turn by more than ``max_turn`` degrees on any of ``shapes`` (``(vertices, normals)`` pairs, the
    first the neutral head) or whose stretch from ``rest`` (:func:`stretch`) they lift above
    ``max_stretch`` (the wrap's target) and above its stretch without them, until none is left.

    A wrinkle's relief tilts the surface little (a fold 0.5 px deep and 2 px wide: 14 degrees);
    a triangle turned further stands on a step the map's fade did not reach (a lid over its
    socket, a nostril), and turned by 90 it is folded over.
    """
    d = np.asarray(offsets, np.float64).copy()
    limit = np.cos(np.radians(max_turn))
    n_weld = int(weld.max()) + 1
    planes = [_plane(rest, tri) for tri in triangles]
    allowed = [np.maximum(stretch(rest, shapes[0][0], tri, p), max_stretch) for tri, p in zip(triangles, planes)]
    before = [[_face_normals(v, tri) for tri in triangles] for v, _ in shapes]
    changed = d != 0  # only a triangle with a corner whose offset changed can change its verdict
    k = 0
    while changed.any():  # ends: every round zeroes or halves an offset, and at 0 a triangle is as wrapped
        bad = np.zeros(len(d), bool)
        for s, (vertices, normals) in enumerate(shapes):
            for t, tri in enumerate(triangles):
                check = np.flatnonzero(changed[tri].any(axis=1))
                sub = tri[check]
                moved = vertices + d[:, None] * normals
                wrong = np.einsum("ij,ij->i", before[s][t][check], _face_normals(moved, sub)) < limit
                if s == 0:
                    wrong |= stretch(rest, moved, sub, planes[t][check]) > allowed[t][check]
                bad[sub[wrong].ravel()] = True
        bad = (np.bincount(weld, bad, n_weld) > 0)[weld] & (d != 0)
        d[bad] *= 0.5 if k < halvings else 0.0
        changed, k = bad, k + 1
    return d


_REFINED: dict = {}


def refined_template(template: HeadTemplate, levels: int) -> tuple[HeadTemplate, Refinement]:
    """``template`` with its face skin (:func:`face_region`) refined ``levels`` times, and the
    refinement; every per-vertex array interpolated, the landmarks' triangles found again.

    Kept for the process (the template is).
    """
    key = (id(template), levels)
    if key in _REFINED and _REFINED[key][0] is template:
        return _REFINED[key][1:]
    mesh = template.mesh
    region = np.zeros(len(mesh.triangles), bool)
    skin = template.part[mesh.triangles[:, 0]] == 0
    region[skin] = face_region(mesh.vertices, mesh.triangles[skin], template.landmarks)
    ref = refine_triangles(mesh.vertices, mesh.triangles, template.weld, region, levels)
    first_parent = ref.weights.indices[ref.weights.indptr[:-1]]
    lm_t, lm_b = ref.locate(template.landmark_triangle, template.landmark_barycentric)
    mg_t, mg_b = ref.locate(template.margin_triangle, template.margin_barycentric)
    refined = replace(template, mesh=Mesh(ref.interpolate(mesh.vertices), ref.triangles, uv=ref.interpolate(mesh.uv)),
                      part=template.part[first_parent], weld=ref.weld, n_welded=ref.n_welded,
                      deltas=ref.interpolate(template.deltas, axis=1), landmark_triangle=lm_t,
                      landmark_barycentric=lm_b, margin_triangle=mg_t, margin_barycentric=mg_b)
    _REFINED[key] = (template, refined, ref)
    logger.info("head refined %d times in the face: %d -> %d vertices, %d -> %d triangles", levels,
                len(mesh.vertices), ref.n_vertices, len(mesh.triangles), len(ref.triangles))
    return refined, ref


def skin_normals(template: HeadTemplate, vertices: np.ndarray) -> np.ndarray:
    """(N, 3) area-weighted unit normals of the skin, equal on seam copies (0 on helpers): the
    normals the bake offsets its texels along (:func:`lifelike.head.bake.seam_normals`)."""
    welded = np.zeros((template.n_welded, 3))
    welded[template.weld] = vertices
    normals = vertex_normals(welded, template.weld[template.skin_triangles])[template.weld]
    normals[template.part != 0] = 0.0
    return normals


def faded(displacement: np.ndarray, seen: np.ndarray, covered: np.ndarray, radius: float) -> np.ndarray:
    """``displacement`` faded to 0 within ``radius`` texels of the island texels the bake did not
    measure (:attr:`lifelike.head.bake.HeadMaps.seen`): the map is 0 there, and a vertex beside
    them would stand on a step (the lids over the eye, the nostrils, the lips' slit, the face's
    edge); texels outside the islands (gutters, seams) do not count."""
    import cv2

    unmeasured = covered & ~seen
    distance = cv2.distanceTransform((~unmeasured).astype(np.uint8), cv2.DIST_L2, 5)
    return displacement * np.clip(distance / max(radius, 1e-9), 0.0, 1.0)


def finer_than(displacement: np.ndarray, seen: np.ndarray, radius: float) -> np.ndarray:
    """The part of ``displacement`` finer than ``radius`` texels: the map less its Gaussian average
    (standard deviation ``radius``) over the measured texels ``seen`` (0 elsewhere).

    What the template's vertices, ``radius`` apart, could hold the wrap already decided; what
    the refinement adds is the relief between them (wrinkles, folds), not a second wrap.
    """
    import cv2

    weight = seen.astype(np.float64)
    blur = lambda a: cv2.GaussianBlur(a, (0, 0), radius)  # noqa: E731
    smooth = blur(displacement * weight) / np.maximum(blur(weight), 1e-6)
    return np.where(seen, displacement - smooth, 0.0)


def uv_spacing(template: HeadTemplate, size: int) -> float:
    """Median UV edge length of the template's face skin (:func:`face_region`), in texels of a
    ``size`` map: the coarse vertices' spacing, the width over which :func:`faded` ramps."""
    tri = template.skin_triangles
    face = tri[face_region(template.mesh.vertices, tri, template.landmarks)]
    uv = template.mesh.uv
    return float(np.median(np.linalg.norm(uv[face[:, [1, 2, 0]]] - uv[face], axis=2))) * size


def refine_wrap(template: HeadTemplate, wrap: WrapResult, refined: HeadTemplate, refinement: Refinement,
                maps) -> tuple[WrapResult, np.ndarray]:
    """``wrap`` on the refined topology, every skin vertex moved along its normal by the baked
    displacement (:class:`lifelike.head.bake.HeadMaps`, image-space pixels) faded beside the
    texels it did not measure (:func:`faded`, over one coarse edge, :func:`uv_spacing`) and held
    back where it would turn a triangle by more than 45 degrees or stretch it beyond 2
    (:func:`limit_offsets`); and the
    ``(n,)`` offsets applied.

    The new vertices' normals are their parents' interpolated and normalised, as each texel's in
    the bake, so a vertex lands where its texel's ray met the detailed surface. The neutral head
    takes the offsets measured on the posed one (the map is worn neutral, like the textures).
    """
    skin = refined.part == 0
    spacing = uv_spacing(template, maps.seen.shape[0])
    displacement = faded(finer_than(maps.displacement, maps.seen, spacing), maps.seen, maps.covered, spacing)
    offsets = np.zeros(refinement.n_vertices)
    offsets[skin] = vertex_offsets(refined.mesh.uv[skin], refinement.weld[skin], displacement)
    shapes = [(refinement.interpolate(v), unit_rows(refinement.interpolate(skin_normals(template, v))))
              for v in ([wrap.mesh.vertices] + ([] if wrap.posed is None else [wrap.posed]))]
    # the exported triangles, and the template's (whose corners are the refined head's first vertices)
    aligned = refinement.interpolate(wrap.aligned)
    offsets = limit_offsets(offsets, shapes, [refined.skin_triangles, template.skin_triangles], refinement.weld, aligned)
    moved = [v + offsets[:, None] * n for v, n in shapes]  # neutral, then posed if any
    fine = replace(wrap, mesh=Mesh(moved[0], refined.mesh.triangles, uv=refined.mesh.uv),
                   aligned=aligned, posed=moved[1] if len(moved) > 1 else None,
                   pulled=refinement.interpolate(wrap.pulled.astype(np.float64)) > 0.5)
    return fine, offsets


def residual_map(maps, fine_samples, offsets: np.ndarray) -> np.ndarray:
    """(S, S) the displacement the refined head's geometry does not hold: at each measured texel
    (``fine_samples``, :func:`refined_samples`) the map less the vertices' ``offsets`` interpolated
    over the refined triangles; 0 elsewhere, with the bake's gutter."""
    from lifelike.head.texels import pad_gutter

    size = maps.seen.shape[0]
    rows, cols = fine_samples.rows, fine_samples.cols
    out = np.zeros((size, size))
    out[rows, cols] = maps.displacement[rows, cols] - fine_samples.interpolate(offsets)
    out[~maps.seen] = 0.0
    return pad_gutter([out], maps.covered, max(size // 128, 1))[0]


def refined_samples(samples, refinement: Refinement, coarse_skin: np.ndarray, fine: Mesh, fine_skin: np.ndarray,
                    where: np.ndarray | None = None):
    """The texel samples (:class:`lifelike.head.texels.TexelSamples`) of the refined skin ``fine``
    from the coarse skin's ``samples`` (those ``where`` selects), without rasterising again: each
    texel's point lies in one child of its coarse triangle (:meth:`Refinement.locate`).
    ``coarse_skin`` / ``fine_skin``: the whole mesh's triangle of each skin triangle, before and
    after the refinement."""
    from lifelike.head.texels import TexelSamples

    pick = slice(None) if where is None else where
    rows, cols = samples.rows[pick], samples.cols[pick]
    tri, bary = refinement.locate(coarse_skin[samples.triangle[pick]], samples.barycentric[pick])
    local = np.full(len(refinement.triangles), -1, np.int64)
    local[fine_skin] = np.arange(len(fine_skin))
    tri = local[tri]
    k = len(tri)
    weights = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(k), 3), fine.triangles[tri].ravel())),
                            shape=(k, fine.n_vertices))
    return TexelSamples(rows, cols, tri, bary, samples.covered, weights)


def rebased_normal_map(maps, coarse: Mesh, fine: Mesh, fine_samples, detail_normals: np.ndarray,
                       transform) -> np.ndarray:
    """(S, S, 3) the tangent-space normal map baked again on the refined, displaced skin ``fine``
    (``fine_samples``: its texels, :func:`refined_samples`).

    The bake expressed chapter 2's detailed normal in the frame of the coarse skin ``coarse`` (the
    posed skin it was baked on); a viewer applies the map in the frame of the mesh it is given,
    whose normals now carry the relief the geometry holds, so the map read in the old frame would
    count that relief twice. Each measured texel's hit point (its coarse point ``P + t N``) is
    found again and the same detailed normal is written in ``fine``'s frame
    (:func:`lifelike.head.bake._normal_map`, the glTF writer's tangents).
    """
    from lifelike.head.bake import _normal_map, seam_normals
    from lifelike.head.texels import pad_gutter, texel_samples

    size = maps.seen.shape[0]
    before = texel_samples(coarse, size)
    ok = maps.seen[before.rows, before.cols]
    p = before.interpolate(coarse.vertices, ok)
    n = unit_rows(before.interpolate(seam_normals(coarse.vertices, coarse.triangles), ok))
    hit = np.zeros((size, size, 2))
    hit[before.rows[ok], before.cols[ok]] = (p + maps.displacement[before.rows[ok], before.cols[ok], None] * n)[:, :2]
    after = fine_samples
    ok = maps.seen[after.rows, after.cols]
    normal = _normal_map(fine, seam_normals(fine.vertices, fine.triangles), after, ok,
                         hit[after.rows[ok], after.cols[ok]], detail_normals, transform)
    return pad_gutter([normal], maps.covered, max(size // 128, 1))[0]
