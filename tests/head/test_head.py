"""Head wrap: the template onto itself, onto a similarity of itself, and the bake."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lifelike.face.landmarks import IBUG68  # noqa: E402
from lifelike.head.contour import contour_lines, contour_normals
from lifelike.head.bake import apply_displacement, bake_maps, mirror_vertices  # noqa: E402
from lifelike.head.template import PARTS  # noqa: E402
from lifelike.head.pose import fit_points
from lifelike.head.wrap import wrap_head  # noqa: E402
from lifelike.io.units import export_transform  # noqa: E402
from lifelike.render.raster import interpolate, rasterize, vertex_normals  # noqa: E402
from lifelike.types import Landmarks, PixelSurface  # noqa: E402
from lifelike.vectors import unit_rows  # noqa: E402

SIZE = 400
_YUP_TO_IMAGE = np.diag([1.0, -1.0, -1.0])


def _place(template, scale=1500.0, rotation=np.eye(3)):
    """Template vertices in image space: a similarity of the Y-up template, head centred."""
    r = _YUP_TO_IMAGE @ rotation
    v = scale * template.mesh.vertices @ r.T
    centre = v[template.part == 0].mean(axis=0)
    return v - centre + np.array([SIZE / 2, SIZE / 2, 0.0]), scale, r


def _scene(template, vertices, bump=None):
    """A PixelSurface rendered from the placed skin (optionally displaced) and matching Landmarks."""
    skin = template.skin_triangles
    shown = vertices if bump is None else bump
    frags = rasterize(shown, skin, SIZE, SIZE, cull_backfaces=True)
    normals = interpolate(frags, vertex_normals(shown, skin))
    normals /= np.maximum(np.linalg.norm(normals, axis=2, keepdims=True), 1e-12)
    tri, bary = fit_points(template)  # a detector's lid and inner-lip points lie on their margins
    lm = np.einsum("kj,kjd->kd", bary, vertices[template.mesh.triangles[tri]])
    # a detector's jaw contour is the face's outline: each point on the occluding contour
    lines = contour_lines(template)
    for _ in range(3):  # the outline's normals are the outline's own
        lm[:17] = lines.march(vertices, contour_normals(lm)) @ vertices
    # the face: inside the jaw and brow contour, facing the camera
    import cv2

    face = np.zeros((SIZE, SIZE), np.uint8)
    cv2.fillConvexPoly(face, cv2.convexHull(np.round(lm[:27, :2]).astype(np.int32)), 1)
    mask = frags.mask & face.astype(bool) & (normals[..., 2] < -0.3)
    depth = np.where(frags.mask, frags.depth, np.nan)
    points = np.repeat(lm.mean(axis=0, keepdims=True), 478, axis=0)
    points[IBUG68] = lm
    for label, index in ((1, 473), (2, 468)):  # iris landmarks on the corneas of the placed eyes
        eye = np.flatnonzero(template.part == label)
        z = template.mesh.vertices[eye, 2]  # the cornea: the eye's front along the head's forward (+z)
        points[index] = vertices[eye[z >= z.max() - 0.1 * np.ptp(z)]].mean(axis=0)
    landmarks = Landmarks(points=points, box=np.r_[lm[:, :2].min(0), lm[:, :2].max(0)], confidence=1.0)
    return PixelSurface(depth=depth, normals=normals, mask=mask), landmarks


def test_template_is_a_whole_head(template):
    mesh = template.mesh
    assert mesh.uv is not None and mesh.uv.min() >= 0 and mesh.uv.max() <= 1
    counts = np.bincount(template.part, minlength=len(PARTS))
    assert (counts > 0).all()
    skin = mesh.vertices[template.part == 0]
    # head and neck: taller than wide, from above the crown to below the chin
    assert np.ptp(skin[:, 1]) > np.ptp(skin[:, 0])
    assert len(template.names) == 59 and "smile" in template.names and "jawOpen" in template.names
    fitted = np.einsum("kj,kjd->kd", template.landmark_barycentric, mesh.vertices[mesh.triangles[template.landmark_triangle]])
    assert np.abs(fitted - template.landmarks).max() < 1e-3  # metres: on the skin
    # seam copies share a welded vertex and the same position
    w = np.zeros((template.n_welded, 3))
    w[template.weld] = mesh.vertices
    assert np.abs(w[template.weld] - mesh.vertices).max() == 0


def test_atlas_islands_fill_the_square_without_overlap(template):
    from lifelike.head.layout import uv_islands

    skin = template.skin_triangles
    uv = template.mesh.uv
    label = uv_islands(uv, skin)
    boxes = [(uv[label == i].min(axis=0), uv[label == i].max(axis=0)) for i in np.unique(label[label >= 0])]
    boxes += [(np.array([u0, v0]), np.array([u1, v1])) for u0, u1, v0, v1 in template.patches.values()]
    assert set(template.patches) == {"eye", "teeth", "tongue"}
    for i, (lo, hi) in enumerate(boxes):
        assert lo.min() >= 0 and hi.max() <= 1
        for lo2, hi2 in boxes[i + 1:]:
            assert (hi <= lo2).any() or (hi2 <= lo).any()  # disjoint rectangles
    e1, e2 = uv[skin[:, 1]] - uv[skin[:, 0]], uv[skin[:, 2]] - uv[skin[:, 0]]
    coverage = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    assert coverage > 0.4, coverage  # MakeHuman's layout, bounding-box scaled: 0.22


def _face_size(template, vertices):
    lm = np.einsum("kj,kjd->kd", template.landmark_barycentric, vertices[template.mesh.triangles[template.landmark_triangle]])
    return float(np.linalg.norm(np.ptp(lm, axis=0)))


def test_wrap_onto_itself_is_unchanged(template):
    placed, _, _ = _place(template)
    surface, landmarks = _scene(template, placed)
    result = wrap_head(template, surface, landmarks)
    error = np.linalg.norm(result.mesh.vertices - placed, axis=1)
    size = _face_size(template, placed)
    assert error.max() < 0.005 * size, error.max() / size
    assert result.pulled.sum() > 300  # the data term was active, not just the landmarks


def test_wrap_onto_a_similarity_gives_the_similarity(template):
    rotation = Rotation.from_euler("xyz", [8, -20, 12], degrees=True).as_matrix()
    placed, scale, r = _place(template, scale=1200.0, rotation=rotation)
    surface, landmarks = _scene(template, placed)
    result = wrap_head(template, surface, landmarks)
    assert result.scale == pytest.approx(scale, rel=1e-3)
    assert np.abs(result.rotation - r).max() < 1e-3
    error = np.linalg.norm(result.mesh.vertices - placed, axis=1)
    assert error.max() < 0.005 * _face_size(template, placed)


def test_an_open_mouth_is_posed_and_the_neutral_head_recovered(template):
    from dataclasses import replace

    from lifelike.head.wrap import WrapOptions

    placed, scale, r = _place(template)
    truth = {"jawOpen": 0.4, "mouthSmileLeft": 0.5, "mouthSmileRight": 0.5}
    offsets = sum(w * template.deltas[template.names.index(u)] for u, w in truth.items())
    posed = placed + scale * offsets @ r.T  # the photo: an open smile
    surface, landmarks = _scene(template, posed)
    size = _face_size(template, placed)
    skin = template.part == 0
    result = wrap_head(template, surface, landmarks)
    for unit, weight in truth.items():
        assert result.pose[unit] == pytest.approx(weight, abs=0.1), result.pose
    neutral_error = np.linalg.norm(result.mesh.vertices - placed, axis=1)[skin].max() / size
    posed_error = np.linalg.norm(result.posed - posed, axis=1)[skin].max() / size
    assert neutral_error < 0.012 and posed_error < 0.012, (neutral_error, posed_error)  # measured 0.63 %, 0.54 %
    # without the pose the closed template is dragged open: lips over the teeth, 6 % off
    unposed = wrap_head(template, surface, landmarks, replace(WrapOptions(), mouth_units=()))
    assert np.linalg.norm(unposed.posed - posed, axis=1)[skin].max() / size > 3 * posed_error
    # a closed mouth is not posed
    closed, _ = _scene(template, placed)
    pose = wrap_head(template, closed, _scene(template, placed)[1]).pose
    assert not set(pose) & set(WrapOptions().mouth_units) and max(pose.values()) < 0.05, pose


def test_half_closed_lids_are_posed_on_their_margins(template):
    """The lids' landmarks pose eyeBlink at the lid margins (at the socket's back wall they closed
    every eye), and the posed head's lids then meet the photo's."""
    placed, scale, r = _place(template)
    offsets = sum(0.5 * template.deltas[template.names.index(u)] for u in ("eyeBlinkLeft", "eyeBlinkRight"))
    surface, landmarks = _scene(template, placed + scale * offsets @ r.T)
    result = wrap_head(template, surface, landmarks)
    assert result.pose["eyeBlinkLeft"] == pytest.approx(0.5, abs=0.12), result.pose
    assert result.pose["eyeBlinkRight"] == pytest.approx(0.5, abs=0.12), result.pose
    tri, bary = fit_points(template)
    lids = [37, 38, 40, 41, 43, 44, 46, 47]
    on_head = np.einsum("kj,kjd->kd", bary[lids], result.posed[template.mesh.triangles[tri[lids]]])
    error = np.linalg.norm(on_head[:, :2] - landmarks.points[IBUG68][lids, :2], axis=1).max()
    opening = np.linalg.norm(landmarks.points[IBUG68][38, :2] - landmarks.points[IBUG68][40, :2])
    assert error < 0.5 * opening, (error, opening)


def _bumped_scene(template):
    """The placed template with smooth bumps along its normals (up to 1.5 px, about 1 mm): the
    detailed surface, known exactly, and the scene rendered from it."""
    placed, _, _ = _place(template)
    skin_v = template.part == 0
    normals = vertex_normals(placed, template.skin_triangles)
    rng = np.random.default_rng(3)
    centres = placed[rng.choice(np.flatnonzero(skin_v), 12, replace=False)]
    d2 = ((placed[:, None, :] - centres[None]) ** 2).sum(axis=2)
    height = 1.5 * np.exp(-d2 / (2 * 8.0 ** 2)).sum(axis=1) * skin_v
    bumped = placed + height[:, None] * normals
    surface, landmarks = _scene(template, placed, bump=bumped)
    return placed, bumped, surface, landmarks


def test_baked_displacement_reproduces_the_detailed_surface(template):
    from scipy.ndimage import map_coordinates

    from lifelike.head.bake import seam_normals, texel_samples
    from lifelike.types import Mesh

    _, bumped, surface, landmarks = _bumped_scene(template)
    result = wrap_head(template, surface, landmarks)
    keep = np.flatnonzero(template.part == 0)
    remap = np.full(len(bumped), -1)
    remap[keep] = np.arange(keep.size)
    skin = Mesh(result.mesh.vertices[keep], remap[template.skin_triangles], uv=template.mesh.uv[keep])
    truth = Mesh(bumped[keep], skin.triangles)
    tf = export_transform(landmarks)
    photo = np.full((SIZE, SIZE, 3), 0.6, np.float32)
    size = 1024
    maps = bake_maps(skin, mirror_vertices(template.mesh.vertices[keep]), surface, photo, photo, tf, size=size)
    mm = tf.scale * 1000
    depth = np.nan_to_num(surface.depth)

    def hidden(points):  # the true point is behind the surface the camera sees
        return points[:, 2] > map_coordinates(depth, [points[:, 1], points[:, 0]], order=1) + 0.5

    def off_surface(points, true_points, true_normals):  # distance to the true surface's tangent plane there
        return np.abs(np.einsum("ij,ij->i", points - true_points, true_normals)) * mm

    # 1. every texel the bake measured: P + d N against the same (triangle, barycentric) point of
    # the detailed mesh. Excluded: texels whose true point the camera cannot see (a handful at the
    # mouth corners, where bumps along the normals fold the test's surface over itself).
    samples = texel_samples(skin, size)
    seen = maps.seen[samples.rows, samples.cols]
    p = samples.interpolate(skin.vertices)[seen]
    n = samples.interpolate(seam_normals(skin.vertices, skin.triangles))[seen]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = samples.interpolate(truth.vertices)[seen]
    e1, e2 = (truth.vertices[truth.triangles[samples.triangle[seen], k]] - truth.vertices[truth.triangles[samples.triangle[seen], 0]] for k in (1, 2))
    qn = np.cross(e1, e2)
    qn /= np.linalg.norm(qn, axis=1, keepdims=True)
    visible = ~hidden(q)
    baked = p + maps.displacement[samples.rows, samples.cols][seen, None] * n
    error = off_surface(baked, q, qn)[visible]
    assert seen.sum() > 15000 and (~visible).sum() < 0.002 * seen.sum(), (seen.sum(), (~visible).sum())
    assert error.max() < 0.5, np.sort(error)[-5:]  # measured: 0.21 mm max, 0.05 mm p99
    assert np.percentile(off_surface(p, q, qn)[visible], 99) > 0.5  # without the map the detail is missing

    # 2. the map applied to the wrapped head's vertices (bilinear lookup, along the vertex normal),
    # at every vertex whose own texel was measured and whose true point is visible
    moved = apply_displacement(skin, maps.displacement)
    col = np.clip(np.rint(skin.uv[:, 0] * size - 0.5).astype(int), 0, size - 1)
    row = np.clip(np.rint((1 - skin.uv[:, 1]) * size - 0.5).astype(int), 0, size - 1)
    measured = maps.seen[row, col] & ~hidden(truth.vertices)
    vertex_error = off_surface(moved, truth.vertices, vertex_normals(truth.vertices, truth.triangles))[measured]
    assert measured.sum() > 1000
    assert vertex_error.max() < 0.5, np.sort(vertex_error)[-5:]  # measured: 0.39 mm max, 0.19 mm p99

    # 3. the refined head (lifelike.head.subdivide): its vertices hold the relief finer than the
    # template's spacing and the map what remains (residual_map); both together put the new
    # vertices, midpoints of the template's edges, on the true surface where the map is measured
    from dataclasses import replace

    from lifelike.head.subdivide import refine_wrap, refined_samples, refined_template, residual_map, sample_map
    from lifelike.head.output import _skin_triangles, _split

    refined, ref = refined_template(template, 1)
    fine, offsets = refine_wrap(template, replace(result, posed=None), refined, ref, maps)
    fine_skin = _split(refined, fine.mesh.vertices)[0]["skin"]
    where = maps.seen[samples.rows, samples.cols]
    texels = refined_samples(samples, ref, _skin_triangles(template), fine_skin, _skin_triangles(refined), where=where)
    rest = residual_map(maps, texels, offsets[refined.part == 0])
    n = len(template.mesh.vertices)
    normals = unit_rows(ref.interpolate(vertex_normals(result.mesh.vertices, template.skin_triangles))[n:])
    truth_fine = ref.interpolate(bumped)[n:]  # the true surface is flat between the template's vertices
    truth_n = unit_rows(ref.interpolate(vertex_normals(bumped, template.skin_triangles))[n:])
    col = np.clip(np.rint(refined.mesh.uv[n:, 0] * size - 0.5).astype(int), 0, size - 1)
    row = np.clip(np.rint((1 - refined.mesh.uv[n:, 1]) * size - 0.5).astype(int), 0, size - 1)
    measured = maps.seen[row, col] & ~hidden(truth_fine)
    both = fine.mesh.vertices[n:] + sample_map(rest, refined.mesh.uv[n:])[:, None] * normals
    error = np.abs(np.einsum("ij,ij->i", both - truth_fine, truth_n))[measured] * mm
    plain = np.abs(np.einsum("ij,ij->i", ref.interpolate(result.mesh.vertices)[n:] - truth_fine, truth_n))[measured] * mm
    assert measured.sum() > 1000
    assert np.percentile(error, 99) < 0.3, np.sort(error)[-5:]  # measured: 0.14 mm p99
    assert np.percentile(plain, 99) > 0.5  # undisplaced midpoints miss it: 1.06 mm p99


def test_the_head_carries_the_rigs_shapes():
    from lifelike.head.output import head_shape_indices

    names = ("jawOpen", "eyeBlinkLeft", "smile", "sad")
    assert head_shape_indices(names, None) == []  # no expressions asked: a head without shapes
    assert head_shape_indices(names, SimpleNamespace(names=("sad", "smile"))) == [3, 2]  # the rig's order
    assert head_shape_indices(names, SimpleNamespace(names=("sad", "wink"))) == [3]
    assert head_shape_indices(names, SimpleNamespace(names=("wink",))) == [0, 1, 2, 3]  # a user template's own


def test_write_head_files_and_rig(template, tmp_path):
    from PIL import Image

    from lifelike.head.output import write_head
    from lifelike.io.gltf import read_glb
    from lifelike.pipeline import Character
    from lifelike.types import Lighting, Photo

    rotation = Rotation.from_euler("y", 10, degrees=True).as_matrix()
    placed, _, _ = _place(template, rotation=rotation)
    surface, landmarks = _scene(template, placed)
    pixels = np.full((SIZE, SIZE, 3), 0.5, np.float32)
    pixels[surface.mask] = (0.8, 0.6, 0.5)
    character = Character(photo=Photo(pixels), landmarks=landmarks, masks=None, coarse=None, surface=surface,
                          mesh=None, stride=1, head_rotation=np.eye(3),
                          lighting=Lighting(np.zeros((3, 9)), pixels, np.array([0.8, 0.6, 0.5])),
                          rig=SimpleNamespace(names=template.names))  # the default rig's 52 + 7 names
    files = write_head(character, tmp_path, map_size=512)
    assert files["glb"] == "character.glb" and files["usd"] == "character.usdz"
    for key in ("glb", "usd", "head_png", "head_color", "head_normal", "head_displacement"):
        assert (tmp_path / files[key]).is_file(), key
    scene = read_glb(tmp_path / files["glb"])
    assert len(scene.morph_targets) == 59 and "smile" in scene.morph_targets
    # the skin in the refined template's vertex order (lifelike.head.subdivide): the same for every person
    from lifelike.head.output import REFINE_LEVELS
    from lifelike.head.subdivide import refined_template

    template = refined_template(template, REFINE_LEVELS)[0]
    assert scene.mesh.n_vertices == (template.part == 0).sum()
    _assert_head_picture_shows_photo_front_side_smile(np.asarray(Image.open(tmp_path / files["head_png"]).convert("RGB")))
    from gltf_validator import validate_gltf

    assert validate_gltf(tmp_path / files["glb"])["issues"]["numErrors"] == 0
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(tmp_path / files["usd"]))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1 and len(meshes[0].GetPointsAttr().Get()) == len(template.mesh.vertices)  # eyes, teeth too
    assert len([p for p in stage.Traverse() if p.IsA(UsdSkel.BlendShape)]) == 59
    colour = np.asarray(Image.open(tmp_path / files["head_color"]), np.float64) / 255
    assert np.abs(colour.reshape(-1, 3).mean(axis=0) - (0.8, 0.6, 0.5)).max() < 0.05  # seen, mirrored, filled


def test_smile_lifts_the_mouth_corners_of_the_wrapped_head(template):
    from lifelike.head.rig import head_deltas

    placed, _, _ = _place(template, scale=1300.0)
    surface, landmarks = _scene(template, placed)
    wrap = wrap_head(template, surface, landmarks)
    deltas = head_deltas(template, wrap)
    smile = deltas[template.names.index("smile")]
    corners = template.mesh.triangles[template.landmark_triangle[[48, 54]]]
    lift = np.einsum("kj,kjd->kd", template.landmark_barycentric[[48, 54]], smile[corners])
    assert (lift[:, 1] < -0.5).all()  # image y is down: the corners go up
    assert lift[0, 0] < 0 < lift[1, 0]  # and outward
    # the same topology: on an unchanged wrap the correction is the similarity alone
    plain = head_deltas(template, wrap, correct=False)
    assert np.abs(deltas - plain).max() < 0.05 * np.abs(plain).max()


def _turning_degrees(points: np.ndarray) -> np.ndarray:
    """(n,) angle between the incoming and outgoing edge at each vertex of a closed polyline."""
    out_edge = np.roll(points, -1, axis=0) - points
    in_edge = points - np.roll(points, 1, axis=0)
    cos = np.einsum("ij,ij->i", out_edge, in_edge) / (np.linalg.norm(out_edge, axis=1) * np.linalg.norm(in_edge, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def test_every_boundary_is_a_smooth_loop_and_the_neck_ends_on_one(template):
    """The skin is closed but for one loop round the neck, which turns by at most 25 degrees a
    vertex (a plane cut through MakeHuman's quads left a staircase turning by up to 94); the
    teeth's gum edges by at most 70 (120-130 before; their U-turn behind the molars is real).
    The wrapped head keeps the neck loop smooth (its displacement is smooth there)."""
    from lifelike.head.template import boundary_loops

    welded = np.zeros((template.n_welded, 3))
    welded[template.weld] = template.mesh.vertices
    placed, _, _ = _place(template, rotation=Rotation.from_euler("y", 15, degrees=True).as_matrix())
    surface, landmarks = _scene(template, placed)
    wrapped = np.zeros((template.n_welded, 3))
    wrapped[template.weld] = wrap_head(template, surface, landmarks).mesh.vertices
    for label, name in enumerate(PARTS):
        triangles = template.weld[template.mesh.triangles[template.part[template.mesh.triangles[:, 0]] == label]]
        loops = boundary_loops(triangles)
        if name == "skin":
            assert len(loops) == 1 and len(loops[0]) > 30
            neck = np.asarray(loops[0])
            assert welded[neck, 1].max() < template.landmarks[8, 1]  # below the chin
            assert _turning_degrees(welded[neck]).max() < 25
            assert _turning_degrees(wrapped[neck]).max() < 25
        for loop in loops:
            assert _turning_degrees(welded[np.asarray(loop)]).max() < 70, name


def _assert_head_picture_shows_photo_front_side_smile(sheet: np.ndarray) -> None:
    """What a person checks on head.png: the photo, then the head from the front, the side and smiling,
    each head one lit shape in the middle of its tile, the side's outline not the front's, the smile
    changing the lower face more than the upper."""
    assert sheet.shape == (384, 4 * 384, 3)
    tiles = [sheet[:, k * 384:(k + 1) * 384].astype(np.float64) for k in range(4)]
    heads = [(np.abs(t - t[0, 0]).sum(axis=2) > 30) for t in tiles[1:]]  # not the tile's background colour
    for head in heads:
        rows, cols = np.nonzero(head)
        assert 0.1 < head.mean() < 0.7, "a head fills part of its tile"
        assert abs(cols.mean() - 192) < 60 and abs(rows.mean() - 192) < 80, "centred in its tile"
    front, side, smile = heads
    assert (front ^ side).mean() > 0.02, "the side view has its own outline"
    change = np.abs(tiles[3] - tiles[1]).sum(axis=2) * (front & smile)
    rows = np.nonzero(front)[0]
    middle = int(np.median(rows))
    assert change[middle:].sum() > change[:middle].sum(), "the smile moves the lower face most"



def test_wider_set_eyes_are_reached(template):
    """A photo whose eyes (corners and lids) sit 1.5 % of the face size further apart than the
    template's: the wrapped head's eye corners follow them (an average of the fitted field over 3 %
    of the face, as the wrap had, left 12-19 % of the shift; measured 2-11 % without it)."""
    placed, _, _ = _place(template)
    surface, landmarks = _scene(template, placed)
    shift = 0.015 * _face_size(template, placed)
    points = landmarks.points.copy()
    points[IBUG68[36:42], 0] -= shift  # the eye on the image's left moves left, the other right
    points[IBUG68[42:48], 0] += shift
    result = wrap_head(template, surface, Landmarks(points=points, box=landmarks.box, confidence=1.0))
    corners = [36, 39, 42, 45]
    error = np.linalg.norm(result.landmarks[corners, :2] - points[IBUG68[corners], :2], axis=1)
    assert error.max() < 0.15 * shift, error / shift
