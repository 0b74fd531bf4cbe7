"""The whole MakeHuman head as a wrap template: skin with its UVs, eyes, teeth and tongue.

:func:`lifelike.rig.templates.default_template` keeps only the head *region* of the body group
(welded, no UVs), which is right for expression transfer onto a face sheet. A wrap needs the whole
head: the body group above the shoulders (head, neck, ears), the MakeHuman helpers
``helper-l-eye``/``helper-r-eye``, ``helper-upper-teeth``/``helper-lower-teeth`` and
``helper-tongue``, and the skin's texture coordinates. The skin is split at UV seams (one vertex
per distinct ``(v, vt)`` pair, as a glTF file needs); :attr:`HeadTemplate.weld` maps the split
vertices back to the welded ones on which geometry is solved. Same CC0 files (the anny wheel, read
as files), same 52 ARKit units, same cache as the default template.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lifelike.head.layout import pack_islands
from lifelike.render.raster import rasterize
from lifelike.rig.hair import attach_roots
from lifelike.rig.templates import (
    _BUILD_VERSION, _DM_TO_M, anny_files, cached_build, default_template, thesis7_recipes,
)
from lifelike.types import Mesh

__all__ = ["HeadTemplate", "head_template", "PARTS", "boundary_loops", "smooth_boundaries", "neck_loop"]

logger = logging.getLogger(__name__)

#: Part labels (index = value of :attr:`HeadTemplate.part`) and their MakeHuman groups.
PARTS = ("skin", "eye_left", "eye_right", "teeth_upper", "teeth_lower", "tongue")
_GROUPS = ("body", "helper-l-eye", "helper-r-eye", "helper-upper-teeth", "helper-lower-teeth", "helper-tongue")
_VERSION = "head-7"
_NECK_FRONT_Y = 5.80  # MakeHuman decimetres: the neck's edge loop that starts here at the front ends the head


@dataclass(frozen=True)
class HeadTemplate:
    """The whole template head, Y up, face toward +Z, metres.

    Attributes
    ----------
    mesh : Mesh
        ``vertices (N, 3)``, ``triangles (M, 3)``; ``uv (N, 2)`` in [0, 1] (v up): the MakeHuman
        skin layout's islands, repacked to fill the unit square (:mod:`lifelike.head.layout`;
        helpers get 0).
    part : (N,) int64
        Index into :data:`PARTS` per vertex.
    weld : (N,) int64
        Welded vertex index per vertex (vertices duplicated along UV seams share one).
    n_welded : int
    names : tuple of str
        ``K`` blendshape names: the 52 ARKit units, then the thesis's 7 mixes.
    deltas : (K, N, 3) float32
        Blendshape offsets (metres).
    landmarks : (68, 3) float64
        iBUG-68 points of the default template (the same body vertices), on the skin: the inner
        lips' upper points on the upper lip, the lower ones on the lower lip (they part as the
        jaw opens).
    landmark_triangle : (68,) int64
        Skin triangle each landmark lies on.
    landmark_barycentric : (68, 3) float64
    margin_triangle : (68,) int64
        The same 68 points where a viewer takes them to be (the rig's landmarks, lifted with a
        rim reach): the lid points on the lid margins, not the socket's back wall behind them,
        the inner lips on the lips' surfaces, not the mouth's inside (the upper points on the
        upper lip, the lower on the lower). The wrap poses the lids and pulls the inner lips with
        these; the reprojection error is measured on them.
    margin_barycentric : (68, 3) float64
    patches : dict of str -> (u0, u1, v0, v1)
        Free rectangles of the atlas for the helpers' painted textures (``eye``, ``teeth``,
        ``tongue``; :func:`lifelike.head.layout.pack_islands`).
    """

    mesh: Mesh
    part: np.ndarray
    weld: np.ndarray
    n_welded: int
    names: tuple[str, ...]
    deltas: np.ndarray
    landmarks: np.ndarray
    landmark_triangle: np.ndarray
    landmark_barycentric: np.ndarray
    margin_triangle: np.ndarray
    margin_barycentric: np.ndarray
    patches: dict = field(default_factory=dict)

    @property
    def skin_triangles(self) -> np.ndarray:
        """(m_s, 3) int64: the triangles of the skin part."""
        return self.mesh.triangles[self.part[self.mesh.triangles[:, 0]] == 0]


def _parse_obj(path: Path):
    """Vertices, texture coordinates and ``{group: (faces (f, 4) v, (f, 4) vt)}`` (0-based)."""
    v, vt, faces, group = [], [], {}, None
    with open(path) as handle:
        for line in handle:
            if line.startswith("v "):
                v.append(line.split()[1:4])
            elif line.startswith("vt "):
                vt.append(line.split()[1:3])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f ") and group in _GROUPS:
                corners = [c.split("/") for c in line.split()[1:]]
                faces.setdefault(group, []).append([(int(c[0]) - 1, int(c[1]) - 1) for c in corners])
    out = {}
    for name, rows in faces.items():
        quads = np.array([r if len(r) == 4 else r + [r[-1]] for r in rows], np.int64)  # (f, 4, 2)
        out[name] = (quads[..., 0], quads[..., 1])
    return np.asarray(v, np.float64), np.asarray(vt, np.float64), out


def _quads_to_triangles(q: np.ndarray) -> np.ndarray:
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    return tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]


def _edge_quads(quads: np.ndarray) -> dict:
    """``{(a, b): [quad, ...]}`` for every edge ``a < b`` of ``quads (f, 4)`` (degenerate sides skipped)."""
    out: dict = {}
    for f, q in enumerate(quads.tolist()):
        for k in range(4):
            a, b = q[k], q[(k + 1) % 4]
            if a != b:
                out.setdefault((min(a, b), max(a, b)), []).append(f)
    return out


def neck_loop(v: np.ndarray, quads: np.ndarray, front_y: float = _NECK_FRONT_Y) -> list[int]:
    """The closed edge loop round the neck that passes the front of the neck nearest ``front_y``.

    An edge loop of a quad mesh continues, at every vertex of valence 4, through the edge that
    shares no quad with the one it came by. It starts at the front-most vertex of the body's
    midline near ``front_y`` and its sideways edge. MakeHuman's neck loops run across the neck
    (they rise toward the nape), so the head cut along one ends on a smooth loop, not on the
    staircase a horizontal plane cuts through the quads.
    """
    edges = _edge_quads(quads)
    nbr: dict = {}
    for a, b in edges:
        nbr.setdefault(a, set()).add(b)
        nbr.setdefault(b, set()).add(a)
    cand = [c for c in np.flatnonzero((np.abs(v[:, 0]) < 0.05) & (np.abs(v[:, 1] - front_y) < 0.1) & (v[:, 2] > 0))
            if c in nbr]
    if not cand:
        raise ValueError("no neck vertex on the template's midline")
    start = max(cand, key=lambda c: v[c, 2])
    loop = [start, max(nbr[start], key=lambda x: abs(v[x, 0] - v[start, 0]) - abs(v[x, 1] - v[start, 1]))]
    while True:
        prev, cur = loop[-2], loop[-1]
        came = set(edges[(min(prev, cur), max(prev, cur))])
        nxt = [x for x in nbr[cur] if x != prev and not set(edges[(min(x, cur), max(x, cur))]) & came]
        if len(nbr[cur]) != 4 or len(nxt) != 1 or len(loop) > 1000:
            raise ValueError("the neck edge loop does not close")
        if nxt[0] == loop[0]:
            return loop
        loop.append(nxt[0])


def above_neck_loop(v: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """(f,) bool: the quads on the head's side of :func:`neck_loop` (a flood fill from the crown
    that does not cross the loop's edges)."""
    loop = neck_loop(v, quads)
    cut = {(min(a, b), max(a, b)) for a, b in zip(loop, loop[1:] + loop[:1])}
    edges = _edge_quads(quads)
    keep = np.zeros(len(quads), bool)
    crown = int(np.argmax(v[quads].mean(axis=1)[:, 1]))
    stack = [crown]
    keep[crown] = True
    while stack:
        q = quads[stack.pop()]
        for k in range(4):
            a, b = int(q[k]), int(q[(k + 1) % 4])
            e = (min(a, b), max(a, b))
            if a == b or e in cut:
                continue
            for f in edges[e]:
                if not keep[f]:
                    keep[f] = True
                    stack.append(f)
    return keep


def _boundary_edges(triangles: np.ndarray) -> np.ndarray:
    """``(b, 2)`` int64 edges used by one triangle only, each as (low, high) vertex, sorted.

    One integer key per edge (``low * n + high``): a 1-D unique is ~10x faster than the
    row-wise ``unique(axis=0)`` on a pixel-dense face (~360 k edges).
    """
    t = np.asarray(triangles, np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    low, high = e.min(axis=1), e.max(axis=1)
    n = int(high.max()) + 1 if len(high) else 1
    keys, count = np.unique(low * n + high, return_counts=True)
    single = keys[count == 1]
    return np.stack([single // n, single % n], axis=1)


def boundary_loops(triangles: np.ndarray) -> list[list[int]]:
    """The closed boundary loops of a triangle mesh (edges used by one triangle), vertex lists in order."""
    nbr: dict = {}
    for a, b in _boundary_edges(triangles).tolist():
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    seen, loops = set(), []
    for start in nbr:
        if start in seen:
            continue
        loop, prev = [start], None
        seen.add(start)
        while True:
            nxt = [x for x in nbr[loop[-1]] if x != prev and x not in seen]
            if not nxt:
                break
            prev = loop[-1]
            loop.append(nxt[0])
            seen.add(nxt[0])
        loops.append(loop)
    return loops


def smooth_boundaries(vertices: np.ndarray, triangles: np.ndarray, iterations: int = 100) -> np.ndarray:
    """(n, 3) ``vertices`` with every boundary loop of ``triangles`` smoothed along itself.

    Taubin's lambda/mu smoothing (0.5 / -0.53) of each loop's vertices over their two loop
    neighbours (a low-pass that does not shrink the loop), then each interior vertex next to the
    loop moves by half the mean move of its loop neighbours, so the first row of triangles keeps
    its shape. MakeHuman's neck loop and the teeth's gum edges zigzag by up to 40-130 degrees a
    vertex, the pixel grid's border is a staircase of cells (90 degrees at every step): an
    exported mesh should end on a smooth edge loop. Open chains (where two loops touch at a
    vertex) are left as they are.
    """
    out = np.asarray(vertices, np.float64).copy()
    boundary = {(a, b) for a, b in _boundary_edges(triangles).tolist()}
    # closed loops only (a vertex where two loops touch can leave a chain open: its ends must not be joined)
    loops = [loop for loop in boundary_loops(triangles)
             if len(loop) >= 5 and (min(loop[0], loop[-1]), max(loop[0], loop[-1])) in boundary]
    if not loops:
        return out
    moved = np.zeros(len(out), bool)
    start = out.copy()
    for loop in loops:
        idx = np.asarray(loop)
        p = out[idx]
        for _ in range(iterations):
            for factor in (0.5, -0.53):
                p = p + factor * (0.5 * (np.roll(p, 1, 0) + np.roll(p, -1, 0)) - p)
        out[idx] = p
        moved[idx] = True
    shift = out - start
    ring = triangles[moved[triangles].any(axis=1) & ~moved[triangles].all(axis=1)]
    total = np.zeros_like(out)
    count = np.zeros(len(out))
    for a in range(3):
        for b in range(3):
            src, dst = ring[:, a], ring[:, b]
            use = moved[src] & ~moved[dst]
            np.add.at(total, dst[use], shift[src[use]])
            np.add.at(count, dst[use], 1)
    inner = count > 0
    out[inner] += 0.5 * total[inner] / count[inner, None]
    return out


def _build(base_obj: Path, targets: list[Path]) -> dict[str, np.ndarray]:
    v, vt, groups = _parse_obj(base_obj)
    corners_v, corners_t, parts = [], [], []
    for label, name in enumerate(_GROUPS):
        qv, qt = groups[name]
        if label == 0:
            keep = above_neck_loop(v, qv)
            qv, qt = qv[keep], qt[keep]
        else:
            qt = np.full_like(qt, -1)  # helpers: plain materials, no share of the skin texture
        corners_v.append(qv)
        corners_t.append(qt)
        parts.append(np.full(len(qv), label))
    for group in corners_v:  # the neck and the teeth's gum edges end on smooth loops
        v = smooth_boundaries(v, _quads_to_triangles(group))
    qv, qt, qpart = np.concatenate(corners_v), np.concatenate(corners_t), np.concatenate(parts)
    pairs, inverse = np.unique(np.stack([qv.ravel(), qt.ravel()], axis=1), axis=0, return_inverse=True)
    quads = inverse.reshape(qv.shape)
    source = pairs[:, 0]
    welded, weld = np.unique(source, return_inverse=True)
    part = np.zeros(len(pairs), np.int64)
    part[quads.ravel()] = np.repeat(qpart, 4)
    uv = np.zeros((len(pairs), 2))
    skin = pairs[:, 1] >= 0
    uv[skin] = vt[pairs[skin, 1]]
    triangles = _quads_to_triangles(quads)
    skin_tris = triangles[part[triangles[:, 0]] == 0]
    uv, patches = pack_islands(uv, skin_tris)
    # Triangles are wound as in MakeHuman (counter-clockwise seen from outside, Y up).
    position = {s: i for i, s in enumerate(welded)}
    deltas = np.zeros((len(targets), len(pairs), 3), np.float32)
    names = []
    for k, target in enumerate(targets):
        rows = np.loadtxt(target, comments="#", ndmin=2)
        index = rows[:, 0].astype(np.int64)
        slot = np.array([position.get(i, -1) for i in index])
        field = np.zeros((len(welded), 3), np.float32)
        field[slot[slot >= 0]] = rows[slot >= 0, 1:4] * _DM_TO_M
        deltas[k] = field[weld]
        names.append(target.stem)
    return dict(vertices=v[source] * _DM_TO_M, triangles=triangles, uv=uv, part=part, weld=weld,
                names=np.array(names), deltas=deltas, patch_names=np.array(list(patches)),
                patch_boxes=np.array(list(patches.values())))


def head_template(*, cache_dir: str | os.PathLike | None = None) -> HeadTemplate:
    """The whole MakeHuman head with its UVs, helpers and 52 + 7 blendshapes (built once, cached).

    Parameters
    ----------
    cache_dir : path, optional
        Where to keep the built head (default ``$XDG_CACHE_HOME/lifelike``, as the default template).
    """
    key = None if cache_dir is None else str(cache_dir)
    if key not in _ASSEMBLED:
        def build() -> dict[str, np.ndarray]:
            data = _build(*anny_files())
            data["landmarks"] = _template_landmarks(cache_dir)
            return data

        _ASSEMBLED.clear()  # one template a process: the batch's workers keep theirs
        _ASSEMBLED[key] = _assemble(cached_build("anny_whole_head", _BUILD_VERSION + _VERSION, build,
                                                 cache_dir=cache_dir))
    return _ASSEMBLED[key]


_ASSEMBLED: dict = {}


def _template_landmarks(cache_dir) -> np.ndarray:
    """(68, 3) landmarks of the default template (metres), kept in the head's cache: finding them
    renders the template and runs the face detector (1.5 s of CPU a run).

    The wrap was tuned and measured (UV stretch < 2x) with the lid landmarks where the detector's
    points first hit MakeHuman's head, the socket's back wall (each then attaches to its nearest
    skin triangle); the rig's rim-depth landmarks pull the lid rims and stretch the face's UVs to
    2.3x on ICT faces, so the head keeps those (docs/design/rig.md, "Automatic template landmarks").
    """
    from lifelike.rig.landmarks import template_landmarks

    return np.asarray(template_landmarks(default_template("arkit", cache_dir=cache_dir).rest, rim_reach=None), np.float64)


_MARGINS = {(37, 38, 40, 41): (36, 39), (43, 44, 46, 47): (42, 45), tuple(range(60, 68)): (62, 66)}
_UPPER = (37, 38, 43, 44, 61, 62, 63)  # lid and lip points on the upper side of their opening


def _margin_points(vertices: np.ndarray, skin: np.ndarray, landmarks: np.ndarray, pixels: int = 1024,
                   depth: float = 0.008) -> np.ndarray:
    """(68, 3) the landmarks with the lids and inner lips moved onto the lid margins and lips.

    The detector's lid and inner-lip points, found on a frontal rendering of the template, lie
    over the eye's opening and the lips' parting, and lifting them onto what the pixel shows puts
    them on the socket's back wall or inside the mouth. A viewer takes them to be on the nearest
    edge of the near surface: each moves, in the frontal view, straight up (the upper lid and
    lip) or down (the lower) to the nearest pixel of the skin at most ``depth`` (metres) behind
    its feature's front (the eye corners' depth; the lips' midpoints') and takes that pixel's
    surface point (the mouth corners: the nearest such pixel). The detector's upper-lid points
    on the template's rendering lie half-way down its opening, so the nearest pixel alone would
    put some on the lower lid.
    """
    lo, hi = vertices[skin.ravel()].min(axis=0), vertices[skin.ravel()].max(axis=0)
    scale = (pixels - 1) / max(hi[0] - lo[0], hi[1] - lo[1])
    screen = np.column_stack([(vertices[:, 0] - lo[0]) * scale, (hi[1] - vertices[:, 1]) * scale, -vertices[:, 2] * scale])
    frags = rasterize(screen, skin, pixels, pixels, cull_backfaces=True)
    depth_m = np.where(frags.mask, -frags.depth / scale, -np.inf)  # template z of the front surface
    out = landmarks.copy()
    for points, (a, b) in _MARGINS.items():
        front = min(landmarks[a, 2], landmarks[b, 2]) - depth
        rows, cols = np.nonzero(depth_m >= front)
        for k in points:
            x, y = (landmarks[k, 0] - lo[0]) * scale, (hi[1] - landmarks[k, 1]) * scale
            side = -1 if k in _UPPER else 1 if k not in (60, 64) else 0
            cost = (cols - x) ** 2 + (rows - y) ** 2
            if side and ((np.abs(cols - x) <= 1) & (side * (rows - y) >= 0)).any():
                cost = np.where((np.abs(cols - x) <= 1) & (side * (rows - y) >= 0), cost, np.inf)
            j = int(np.argmin(cost))
            tri = skin[frags.triangle[rows[j], cols[j]]]
            out[k] = frags.barycentric[rows[j], cols[j]] @ vertices[tri]
    return out


def _split_inner_lips(vertices, skin, jaw_open, landmarks, tri, bary, radius: float = 0.004):
    """Attach the inner lips' upper points (61-63) to the upper lip and the lower ones (65-67) to
    the lower lip: on the closed mouth each pair meets, and the nearest triangle alone puts both
    on one lip, so they would not part as the jaw opens. Of the triangles within ``radius``
    (metres) of each point, the upper ones are the half that ``jawOpen`` moves least, the lower
    ones the half it moves most."""
    motion = np.linalg.norm(jaw_open, axis=1)[skin].mean(axis=1)  # per skin triangle
    centroids = vertices[skin].mean(axis=1)
    tri, bary = tri.copy(), bary.copy()
    for points, lower in (([61, 62, 63], False), ([65, 66, 67], True)):
        for k in points:
            near = np.flatnonzero(np.linalg.norm(centroids - landmarks[k], axis=1) < radius)
            if near.size < 2:
                continue
            split = np.median(motion[near])
            near = near[motion[near] >= split] if lower else near[motion[near] <= split]
            t, b = attach_roots(Mesh(vertices, skin[near]), landmarks[k][None])
            tri[k], bary[k] = near[t[0]], b[0]
    return tri, bary


def _assemble(data: dict) -> HeadTemplate:
    mesh = Mesh(np.asarray(data["vertices"], np.float64), np.asarray(data["triangles"], np.int64),
                uv=np.asarray(data["uv"], np.float64))
    part = np.asarray(data["part"], np.int64)
    names = [str(n) for n in data["names"]]
    deltas = np.asarray(data["deltas"], np.float32)
    index = {n: i for i, n in enumerate(names)}
    mixes = []
    for name, weights in thesis7_recipes().items():
        mixes.append(sum(np.float32(w) * deltas[index[u]] for u, w in weights.items()))
        names.append(name)
    deltas = np.concatenate([deltas, np.stack(mixes)]) if mixes else deltas
    landmarks = np.asarray(data["landmarks"], np.float64)
    skin = mesh.triangles[part[mesh.triangles[:, 0]] == 0]
    tri, bary = attach_roots(Mesh(mesh.vertices, skin), landmarks)
    if "jawOpen" in index:
        tri, bary = _split_inner_lips(mesh.vertices, skin, deltas[index["jawOpen"]], landmarks, tri, bary)
        landmarks = np.einsum("kj,kjd->kd", bary, mesh.vertices[skin[tri]])  # on the lips they now follow
    margins = _margin_points(mesh.vertices, skin, landmarks)
    m_tri, m_bary = attach_roots(Mesh(mesh.vertices, skin), margins)
    if "jawOpen" in index:
        m_tri, m_bary = _split_inner_lips(mesh.vertices, skin, deltas[index["jawOpen"]], margins, m_tri, m_bary)
    skin_index = np.flatnonzero(part[mesh.triangles[:, 0]] == 0)
    return HeadTemplate(mesh=mesh, part=part, weld=np.asarray(data["weld"], np.int64),
                        n_welded=int(np.max(data["weld"]) + 1), names=tuple(names), deltas=deltas,
                        landmarks=np.asarray(landmarks, np.float64), landmark_triangle=skin_index[tri],
                        landmark_barycentric=bary, margin_triangle=skin_index[m_tri], margin_barycentric=m_bary,
                        patches={str(n): tuple(float(x) for x in b) for n, b in zip(data["patch_names"], data["patch_boxes"])})
