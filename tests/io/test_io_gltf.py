"""GLB: the Khronos validator passes the full character, and pygltflib, trimesh and our reader
read back exactly what was written (sparse morph targets, tangents, hair lines, animation)."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
import trimesh
from gltf_validator import issues, validate_gltf

from lifelike.io.gltf import GltfTexture, glb_bytes, read_glb, vertex_tangents, write_glb
from lifelike.io.scene import CharacterExport, ExtraMesh, MorphAnimation, MorphTargets
from lifelike.types import Mesh

N_TARGETS = 60


@pytest.fixture
def character(make_grid, make_targets, make_hair, rng, transform):
    mesh = make_grid(30, 40, rng, shuffle=True)
    targets = make_targets(mesh.n_vertices, N_TARGETS, rng, moving=40)
    targets["everything"] = rng.normal(size=(mesh.n_vertices, 3))  # moves all: stored dense
    targets["nothing"] = np.zeros((mesh.n_vertices, 3))
    hair = make_hair(rng)
    # the strands move with every tenth of the first 20 shapes and stay still in the others
    moving = set(list(targets)[:20:2])
    hair_deltas = np.stack([rng.normal(scale=0.3, size=hair.points.shape) if name in moving else np.zeros(hair.points.shape)
                            for name in targets])
    photo = (rng.uniform(size=(40, 30, 3)) * 255).astype(np.uint8)
    normal = np.zeros((40, 30, 3), np.uint8) + np.array([128, 128, 255], np.uint8)
    animation = MorphAnimation(np.array([0.0, 0.5, 1.0]), np.array([[0, 0], [1, 0.5], [0, 1.0]]), ("shape_00", "shape_02"))
    return CharacterExport(
        mesh,
        transform=transform,
        base_color=GltfTexture(photo, "photo"),
        normal_map=GltfTexture(normal, "normal"),
        rig=MorphTargets.of(targets),
        strands=hair,
        strand_deltas=hair_deltas,
        animation=animation,
        extras={"lifelike": {"schema": 1}},
    )


def test_full_character_passes_the_validator(tmp_path, character):
    mesh = character.mesh
    path = write_glb(tmp_path / "character.glb", character)
    report = validate_gltf(path)
    errors, warnings = issues(report, 0), issues(report, 1)
    assert report["issues"]["numErrors"] == 0, errors[:5]
    assert warnings == [], warnings[:5]  # reported: none expected either
    info = report["info"]
    assert info["hasMorphTargets"] and info["animationCount"] == 1 and info["hasTextures"]
    assert info["drawCallCount"] == 2 and info["totalVertexCount"] == mesh.n_vertices + len(character.strands.points)
    assert info["totalTriangleCount"] == mesh.n_triangles


def test_pygltflib_sees_sparse_named_targets_and_bounds(character):
    mesh = character.mesh
    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes(character))
    face, hair = gltf.meshes
    names = list(character.names)
    assert face.extras["targetNames"] == names == face.primitives[0].extras["targetNames"]
    assert len(face.primitives[0].targets) == len(names) == len(face.weights)
    accessors = [gltf.accessors[t["POSITION"] if isinstance(t, dict) else t.POSITION] for t in face.primitives[0].targets]
    assert all(a.sparse is not None and a.sparse.count == 40 for a in accessors[:N_TARGETS])
    assert accessors[N_TARGETS].sparse is None and accessors[N_TARGETS].bufferView is not None  # dense wins
    assert accessors[N_TARGETS + 1].bufferView is None and accessors[N_TARGETS + 1].sparse is None  # all zero
    tf = character.transform
    expected = tf.apply_offsets(character.targets()["shape_05"]).astype(np.float32)
    assert np.allclose(accessors[5].min, expected.min(axis=0)) and np.allclose(accessors[5].max, expected.max(axis=0))
    position = gltf.accessors[face.primitives[0].attributes.POSITION]
    assert np.allclose(position.min, tf.apply(mesh.vertices).min(axis=0), atol=1e-7)
    assert hair.primitives[0].mode == pygltflib.LINES
    assert set(vars(hair.primitives[0].attributes)) >= {"_WIDTH", "_REGION"}
    assert hair.extras["targetNames"] == names  # one weight moves skin and hair
    assert {c.target.node for c in gltf.animations[0].channels} == {0, 1}


def test_reader_round_trip_is_exact(character):
    mesh, tf = character.mesh, character.transform
    scene = read_glb_bytes(glb_bytes(character))
    assert np.allclose(scene.mesh.vertices, tf.apply(mesh.vertices), atol=1e-7)  # float32, order kept
    assert np.array_equal(scene.mesh.triangles, mesh.triangles)
    assert np.allclose(scene.mesh.uv, mesh.uv, atol=1e-7)  # v flipped on write, back on read
    assert list(scene.morph_targets) == list(character.names)
    for name, delta in character.targets().items():
        assert np.allclose(scene.morph_targets[name], tf.apply_offsets(delta), atol=1e-8), name
    hair = character.strands
    assert np.array_equal(scene.strands.counts, hair.counts)
    assert np.allclose(scene.strands.points, tf.apply(hair.points), atol=1e-7)
    assert np.allclose(scene.strands.widths, tf.apply_lengths(hair.widths), atol=1e-9)
    assert np.array_equal(scene.strands.region, hair.region)
    for name, delta in character.strand_targets().items():
        assert np.allclose(scene.strand_morph_targets[name], tf.apply_offsets(delta), atol=1e-8)
    anim = scene.animation
    assert np.allclose(anim.times, [0, 0.5, 1.0])
    assert np.allclose(anim.weights[:, list(scene.morph_targets).index("shape_02")], [0, 0.5, 1.0])
    assert scene.extras == {"lifelike": {"schema": 1}} and len(scene.images) == 2


def read_glb_bytes(data: bytes):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "x.glb"
        path.write_bytes(data)
        return read_glb(path)


def test_trimesh_loads_the_face_with_its_texture(tmp_path, character):
    mesh = character.mesh
    path = write_glb(tmp_path / "c.glb", character)
    scene = trimesh.load(path, process=False)
    faces = [g for g in scene.geometry.values() if isinstance(g, trimesh.Trimesh)]
    assert len(faces) == 1 and len(faces[0].vertices) == mesh.n_vertices


def test_tangents_follow_the_uv_layout(make_grid, transform):
    mesh = make_grid(20, 20)
    positions = transform.apply(mesh.vertices)
    normals = transform.apply_vectors(mesh.normals)
    tangents = vertex_tangents(positions, normals, mesh.uv, mesh.triangles)
    assert np.allclose(np.linalg.norm(tangents[:, :3], axis=1), 1.0)
    assert np.abs(np.sum(tangents[:, :3] * normals, axis=1)).max() < 1e-9
    assert np.all(tangents[:, 3] == 1.0)  # u along +X, v along +Y: right-handed with the +Z normal
    # u grows with the column x: the tangent is the surface's d/dx, (1, 0, dz/dx) in image space
    slope = mesh.normals[:, 0] / -mesh.normals[:, 2]
    along_x = transform.apply_vectors(np.column_stack([np.ones_like(slope), np.zeros_like(slope), slope]))
    along_x /= np.linalg.norm(along_x, axis=1, keepdims=True)
    assert np.sum(tangents[:, :3] * along_x, axis=1).min() > 0.995
    mirrored = vertex_tangents(positions, normals, mesh.uv * [-1, 1], mesh.triangles)
    assert np.all(mirrored[:, 3] == -1.0) and np.sum(mirrored[:, :3] * along_x, axis=1).max() < -0.995


def test_same_inputs_same_bytes(character):
    assert glb_bytes(character) == glb_bytes(character)


def test_bad_inputs_are_rejected(make_grid):
    mesh = make_grid(4, 4)
    with pytest.raises(ValueError, match="morph target"):
        glb_bytes(CharacterExport(mesh, rig=MorphTargets(("a",), np.zeros((1, 3, 3)))))
    with pytest.raises(ValueError, match="not morph targets"):
        glb_bytes(CharacterExport(mesh, rig=MorphTargets(("a",), np.zeros((1, 16, 3))),
                                  animation=MorphAnimation(np.array([0.0]), np.zeros((1, 1)), ("b",))))
    with pytest.raises(ValueError, match="strictly increasing"):
        MorphAnimation(np.array([0.0, 0.0]), np.zeros((2, 1)), ("a",))


def test_missing_or_broken_normals_are_replaced(tmp_path, make_grid):
    mesh = make_grid(10, 12)
    normals = mesh.normals.copy()
    normals[:5] = 0.0
    normals[5:8] = np.nan
    for candidate in (normals, None):
        broken = type(mesh)(mesh.vertices, mesh.triangles, candidate, mesh.uv)
        path = write_glb(tmp_path / "n.glb", CharacterExport(broken))
        assert validate_gltf(path)["issues"]["numErrors"] == 0
        back = read_glb(path).mesh.normals
        assert np.allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-6)
        assert np.all(back[:, 2] < 0)  # the surface faces the camera (-z in image space) everywhere
        if candidate is not None:
            assert np.allclose(back[20:], mesh.normals[20:], atol=1e-6)  # good normals kept


def test_ict_facekit_as_a_template_round_trips(tmp_path, ict_model):
    """A real rig (ICT-FaceKit, 57 dense-ish shapes on 26719 vertices) through GLB and back."""
    model = ict_model
    names = list(model.expression_names)
    mesh = Mesh(model.neutral, model.triangles)
    deltas = {n: np.asarray(d, np.float64) for n, d in zip(names, model.expression_deltas)}
    path = write_glb(tmp_path / "ict.glb", CharacterExport(mesh, rig=MorphTargets.of(deltas)))
    report = validate_gltf(path)
    assert report["issues"]["numErrors"] == 0
    scene = read_glb(path, require_targets=True)
    assert list(scene.morph_targets) == names
    worst = max(np.abs(scene.morph_targets[n] - deltas[n]).max() for n in names)
    assert worst < 1e-5 * np.abs(mesh.vertices).max()
    gltf = pygltflib.GLTF2.load_from_bytes(path.read_bytes())
    sparse = sum(gltf.accessors[t["POSITION"]].sparse is not None for t in gltf.meshes[0].primitives[0].targets)
    assert sparse > len(names) // 2  # most ICT shapes move a small part of the head


def test_extra_meshes_are_named_nodes_with_their_own_targets(tmp_path, make_grid, rng, transform):
    face, coarse = make_grid(20, 20), make_grid(6, 6)
    targets = {"smile": rng.normal(size=(face.n_vertices, 3)), "blink": np.zeros((face.n_vertices, 3))}
    coarse_deltas = np.stack([rng.normal(size=(coarse.n_vertices, 3)), np.zeros((coarse.n_vertices, 3))])
    animation = MorphAnimation(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), ("smile",))
    path = write_glb(tmp_path / "x.glb", CharacterExport(
        face, transform=transform, rig=MorphTargets.of(targets), animation=animation,
        extra_meshes=(ExtraMesh("coarse", Mesh(coarse.vertices, coarse.triangles), coarse_deltas),)))
    assert validate_gltf(path)["issues"]["numErrors"] == 0
    gltf = pygltflib.GLTF2.load_from_bytes(path.read_bytes())
    node = next(n for n in gltf.nodes if n.name == "coarse")
    assert gltf.meshes[node.mesh].name == "coarse" and gltf.meshes[node.mesh].extras["targetNames"] == ["smile", "blink"]
    assert {c.target.node for c in gltf.animations[0].channels} == {0, gltf.nodes.index(node)}
    scene = read_glb(path)  # the template reader takes the mesh with the most targets: the face
    assert scene.mesh.n_vertices == face.n_vertices and list(scene.morph_targets) == ["smile", "blink"]
    with pytest.raises(ValueError, match="morph target"):  # an extra mesh's deltas must fit its vertices
        glb_bytes(CharacterExport(face, rig=MorphTargets.of(targets),
                                  extra_meshes=(ExtraMesh("coarse", coarse, np.zeros((2, 3, 3))),)))


def test_morph_normals_turn_the_shading_with_the_shape(tmp_path, make_grid, transform):
    """Tilting a flat patch by a shear target: the NORMAL delta is the exact change of its normal."""
    flat = make_grid(15, 15)
    flat = Mesh(flat.vertices * [1, 1, 0], flat.triangles, None, flat.uv)
    shear = np.zeros((flat.n_vertices, 3))
    shear[:, 2] = 0.5 * flat.vertices[:, 0]  # z = 0.5 x: the plane turns about the y axis
    path = write_glb(tmp_path / "m.glb", CharacterExport(flat, transform=transform, rig=MorphTargets.of({"tilt": shear}),
                                                        morph_normals=True))
    assert validate_gltf(path)["issues"]["numErrors"] == 0
    gltf = pygltflib.GLTF2.load_from_bytes(path.read_bytes())
    target = gltf.meshes[0].primitives[0].targets[0]
    assert "NORMAL" in target
    scene = read_glb(path)
    rest = scene.mesh.normals
    expected = transform.apply_vectors(np.array([0.5, 0.0, -1.0]) / np.sqrt(1.25))  # (dz/dx, dz/dy, -1): to the camera
    from lifelike.io.gltf._read import _Accessors, _load_gltf

    document, blob = _load_gltf(path, path.read_bytes())
    delta = _Accessors(document, [blob], path)(target["NORMAL"])
    assert np.allclose(rest + delta, expected, atol=1e-6)


def test_extras_accept_numpy_values(make_grid):
    extras = {"sh": np.arange(6.0).reshape(2, 3), "count": np.int64(3), "rms": float("nan"), "ok": True}
    scene = read_glb_bytes(glb_bytes(CharacterExport(make_grid(4, 4), extras=extras)))
    assert scene.extras == {"sh": [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]], "count": 3, "ok": True}  # NaN: no value
    with pytest.raises(ValueError, match="JSON data"):
        glb_bytes(CharacterExport(make_grid(4, 4), extras={"bad": object()}))
