"""Mesh and template readers reject malformed files with one clear error type each."""

from __future__ import annotations

import numpy as np
import pytest

from lifelike.errors import InputFileError, LifelikeError, MeshInputError, TemplateError
from lifelike.io.gltf import glb_bytes, read_glb
from lifelike.io.scene import CharacterExport, MorphTargets
from lifelike.io.formats import read_mesh, validate_mesh
from lifelike.io.ply import write_ply
from lifelike.types import Mesh

_TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
        ("v 0 0 inf\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
        (_TRIANGLE + "f 1 2 4\n", "refers to vertex 3 but the mesh has 3"),
        (_TRIANGLE + "f 1 2 2\n", "degenerate"),
        ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate"),  # collinear: zero area
        (_TRIANGLE, "no faces"),
        ("", "empty"),
        ("v 0 0\n" + "f 1 1 1\n", "fewer than 3 numbers"),
        (_TRIANGLE + "f 1 2\n", "fewer than 3 corners"),
        (_TRIANGLE + "f 1 a 3\n", "not a vertex index|malformed"),
    ],
)
def test_obj_reader_rejects(tmp_path, text, match):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(MeshInputError, match=match) as info:
        read_mesh(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_degenerate_triangles_can_be_dropped(tmp_path):
    path = tmp_path / "d.obj"
    path.write_text(_TRIANGLE + "v 1 1 0\nf 1 2 3\nf 1 2 2\nf 2 4 3\n")
    assert read_mesh(path, drop_degenerate=True).triangles.tolist() == [[0, 1, 2], [1, 3, 2]]


def test_missing_folder_and_unknown_suffix(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        read_mesh(tmp_path / "none.obj")
    with pytest.raises(InputFileError, match="folder"):
        read_mesh(tmp_path)
    (tmp_path / "m.stl").write_text("solid")
    with pytest.raises(InputFileError, match="unsupported"):
        read_mesh(tmp_path / "m.stl")


def test_truncated_ply_is_rejected(tmp_path, make_grid):
    path = write_ply(tmp_path / "m.ply", make_grid(10, 10))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    with pytest.raises(MeshInputError, match="truncated"):
        read_mesh(path)


def test_validate_mesh_messages():
    good = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    assert validate_mesh(good) is good
    with pytest.raises(MeshInputError, match="no vertices"):
        validate_mesh(Mesh(np.zeros((0, 3)), np.zeros((0, 3), int)))
    with pytest.raises(MeshInputError, match="no triangles"):
        validate_mesh(Mesh(np.eye(3), np.zeros((0, 3), int)))
    with pytest.raises(MeshInputError, match="refers to vertex -1"):
        validate_mesh(Mesh(np.eye(3), np.array([[0, 1, -1]])))


@pytest.fixture
def glb_file(tmp_path, make_grid, make_targets, rng):
    mesh = make_grid(12, 12)
    path = tmp_path / "template.glb"
    path.write_bytes(glb_bytes(CharacterExport(mesh, rig=MorphTargets.of(make_targets(mesh.n_vertices, 3, rng, moving=10)))))
    return path


def test_template_needs_morph_targets(tmp_path, make_grid, glb_file):
    assert len(read_glb(glb_file, require_targets=True).morph_targets) == 3
    plain = tmp_path / "plain.glb"
    plain.write_bytes(glb_bytes(CharacterExport(make_grid(5, 5))))
    assert read_mesh(plain).n_vertices == 25
    with pytest.raises(TemplateError, match="no morph targets"):
        read_glb(plain, require_targets=True)


def test_truncated_and_corrupt_glb(tmp_path, glb_file):
    data = glb_file.read_bytes()
    cases = {
        "truncated.glb": (data[: len(data) // 2], "truncated"),
        "header.glb": (data[:10], "truncated"),
        "magic.glb": (b"xxxx" + data[4:], "not a GLB"),
        "json.glb": (data[:20] + b"{" * 8 + data[28:], "malformed"),
        "empty.glb": (b"", "empty"),
    }
    for name, (content, match) in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(MeshInputError, match=match):
            read_glb(path)


def test_glb_reader_never_raises_another_type(tmp_path, glb_file, rng):
    """Fuzz: random truncations and byte flips give a LifelikeError or a valid scene, nothing else."""
    data = bytearray(glb_file.read_bytes())
    path = tmp_path / "fuzz.glb"
    for trial in range(60):
        corrupt = bytearray(data)
        if trial % 2:
            corrupt = corrupt[: int(rng.integers(0, len(corrupt)))]
        else:
            for at in rng.integers(0, len(corrupt), 8):
                corrupt[at] = int(rng.integers(0, 256))
        path.write_bytes(bytes(corrupt))
        try:
            read_glb(path)
        except LifelikeError:
            pass


def test_gltf_with_missing_buffer_file(tmp_path):
    (tmp_path / "a.gltf").write_text(
        '{"asset":{"version":"2.0"},"buffers":[{"uri":"a.bin","byteLength":36}],'
        '"bufferViews":[{"buffer":0,"byteLength":36}],'
        '"accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}],'
        '"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]}'
    )
    with pytest.raises(MeshInputError, match="missing"):
        read_mesh(tmp_path / "a.gltf")
    (tmp_path / "a.bin").write_bytes(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes())
    assert read_mesh(tmp_path / "a.gltf").triangles.tolist() == [[0, 1, 2]]


def test_compressed_gltf_is_refused_with_the_fix(tmp_path):
    (tmp_path / "d.gltf").write_text('{"asset":{"version":"2.0"},"extensionsRequired":["KHR_draco_mesh_compression"]}')
    with pytest.raises(MeshInputError, match="re-export without mesh compression"):
        read_mesh(tmp_path / "d.gltf")
    (tmp_path / "v1.gltf").write_text('{"asset":{"version":"1.0"}}')
    with pytest.raises(MeshInputError, match="not a glTF 2.0"):
        read_mesh(tmp_path / "v1.gltf")


def test_reads_a_glb_written_by_another_tool(tmp_path):
    """trimesh's GLB (its own layout, a node transform) reads back as the same placed surface."""
    import trimesh

    box = trimesh.creation.icosphere(subdivisions=2)
    scene = trimesh.Scene()
    placed = np.eye(4)
    placed[:3, :3] = trimesh.transformations.rotation_matrix(0.7, [0, 1, 0])[:3, :3] * 2.0
    placed[:3, 3] = [0.1, -0.2, 0.3]
    scene.add_geometry(box, node_name="ball", transform=placed)
    path = tmp_path / "other.glb"
    path.write_bytes(trimesh.exchange.gltf.export_glb(scene))
    mesh = read_mesh(path)
    expected = trimesh.transform_points(box.vertices, placed)
    assert mesh.n_vertices == len(box.vertices)
    assert np.allclose(mesh.vertices, expected, atol=1e-5)
    assert np.array_equal(mesh.triangles, box.faces)
