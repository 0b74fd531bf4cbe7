"""OBJ and PLY: writer/reader round trips (vertex order kept), textures, extra attributes."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import trimesh

from lifelike.io.formats import read_mesh
from lifelike.io.obj import read_obj
from lifelike.io.ply import read_ply, read_ply_attributes
from lifelike.io.obj import write_obj
from lifelike.io.ply import write_ply
from lifelike.types import Mesh


def _md5(path):
    return hashlib.md5(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("with_transform", [False, True])
def test_obj_round_trip_keeps_vertex_order_and_values(tmp_path, make_grid, rng, transform, with_transform):
    mesh = make_grid(30, 40, rng, shuffle=True)
    tf = transform if with_transform else None
    path = write_obj(tmp_path / "face.obj", mesh, transform=tf)
    back = read_obj(path)
    expected = mesh.vertices if tf is None else tf.apply(mesh.vertices)
    assert back.n_vertices == mesh.n_vertices and back.n_triangles == mesh.n_triangles
    extent = np.abs(expected).max()
    assert np.abs(back.vertices - expected).max() <= 1e-7 * extent  # 8 significant digits
    assert np.array_equal(back.triangles, mesh.triangles)
    assert np.abs(back.uv - mesh.uv).max() < 1e-8
    normals = mesh.normals if tf is None else tf.apply_vectors(mesh.normals)
    assert np.abs(back.normals - normals).max() < 1e-4
    # an independent reader agrees (trimesh keeps the order when told not to process)
    other = trimesh.load(path, process=False, maintain_order=True)
    assert np.allclose(other.vertices, expected, atol=1e-6 * extent)
    assert np.array_equal(other.faces, mesh.triangles)


def test_obj_text_is_exact_for_known_numbers(tmp_path):
    mesh = Mesh(np.array([[0.5, -0.25, 1234.5678], [-0.0, 1e-9, -7.0], [3.0, 2.0, 1.0]]), np.array([[0, 1, 2]]))
    text = write_obj(tmp_path / "m.obj", mesh).read_text()
    lines = [line for line in text.splitlines() if line.startswith(("v ", "f "))]
    assert lines == ["v 0.5000 -0.2500 1234.5678", "v 0.0000 0.0000 -7.0000", "v 3.0000 2.0000 1.0000", "f 1 2 3"]


def test_obj_material_and_texture(tmp_path, make_grid):
    mesh = make_grid(8, 8)
    image = np.zeros((8, 8, 3), np.uint8)
    image[..., 0] = 200
    path = write_obj(tmp_path / "character.obj", mesh, texture_image=image)
    mtl = (tmp_path / "character.mtl").read_text()
    assert "map_Kd character.png" in mtl and "mtllib character.mtl" in path.read_text()
    from PIL import Image

    assert np.array_equal(np.asarray(Image.open(tmp_path / "character.png")), image)
    copied = write_obj(tmp_path / "sub.obj", mesh, texture_path=tmp_path / "character.png")
    assert (copied.parent / "character.png").exists()
    loaded = trimesh.load(path, process=False)
    assert loaded.visual.material.image.size == (8, 8)  # trimesh followed the MTL to the texture


def test_repeated_writes_are_byte_identical(tmp_path, make_grid, transform):
    mesh = make_grid(20, 20)
    attrs = {"displacement": np.linspace(0, 1, mesh.n_vertices)}
    digests = []
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        digests.append(
            (
                _md5(write_obj(tmp_path / folder / "m.obj", mesh, transform=transform)),
                _md5(write_ply(tmp_path / folder / "m.ply", mesh, transform=transform, vertex_attributes=attrs)),
            )
        )
    assert digests[0] == digests[1]


def test_ply_round_trip_with_extra_attributes(tmp_path, make_grid, rng, transform):
    mesh = make_grid(25, 30, rng, shuffle=True)
    n = mesh.n_vertices
    attrs = {
        "displacement": rng.normal(size=n),
        "wrinkle_id": rng.integers(-1, 50, n),
        "hair": rng.uniform(size=n) > 0.5,
        "detail": rng.normal(size=(n, 3)),
    }
    path = write_ply(tmp_path / "m.ply", mesh, transform=transform, vertex_attributes=attrs)
    back = read_ply(path)
    assert np.allclose(back.vertices, transform.apply(mesh.vertices), atol=1e-7)
    assert np.array_equal(back.triangles, mesh.triangles)
    assert np.allclose(back.uv, mesh.uv, atol=1e-6)
    read = read_ply_attributes(path)
    assert np.allclose(read["displacement"], attrs["displacement"], atol=1e-6)
    assert read["wrinkle_id"].dtype == np.int32 and np.array_equal(read["wrinkle_id"], attrs["wrinkle_id"])
    assert np.array_equal(read["hair"].astype(bool), attrs["hair"])
    assert np.allclose(np.column_stack([read[f"detail_{i}"] for i in range(3)]), attrs["detail"], atol=1e-6)
    other = trimesh.load(path, process=False)
    assert np.allclose(other.vertices, back.vertices) and np.array_equal(other.faces, mesh.triangles)


def test_ply_rejects_bad_attribute_names_and_shapes(tmp_path, make_grid):
    mesh = make_grid(4, 4)
    with pytest.raises(ValueError, match="identifier"):
        write_ply(tmp_path / "a.ply", mesh, vertex_attributes={"x": np.zeros(16)})
    with pytest.raises(ValueError, match=r"\(16,\)"):
        write_ply(tmp_path / "a.ply", mesh, vertex_attributes={"d": np.zeros(15)})
    assert not (tmp_path / "a.ply").exists()


def test_ascii_ply_and_quads_are_read(tmp_path):
    text = (
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 0\n4 0 1 2 3\n3 1 4 2\n"
    )
    (tmp_path / "q.ply").write_text(text)
    mesh = read_mesh(tmp_path / "q.ply")
    assert mesh.triangles.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]


def test_obj_reader_handles_polygons_layouts_and_groups(tmp_path):
    text = (
        "# comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 0.5 0.5 0.5\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "g first\nf 1/1 2/2 3/3 4/4\ng second\nf -4/-4 -2/-2 -1/-1\n"
    )
    (tmp_path / "p.obj").write_text(text)
    mesh = read_obj(tmp_path / "p.obj")
    assert mesh.triangles.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]
    assert np.allclose(mesh.uv, [[0, 0], [1, 0], [1, 1], [0, 1]])
    assert read_obj(tmp_path / "p.obj", group="second").triangles.tolist() == [[0, 2, 3]]
    (tmp_path / "mixed.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 1 2 3\n")
    assert read_obj(tmp_path / "mixed.obj").n_triangles == 2


def test_large_obj_round_trip(tmp_path, make_grid, transform):
    mesh = make_grid(300, 340)  # 100k vertices, 200k triangles: the vectorised paths, chunked
    back = read_mesh(write_obj(tmp_path / "big.obj", mesh, transform=transform))
    assert np.abs(back.vertices - transform.apply(mesh.vertices)).max() < 1e-8
    assert np.array_equal(back.triangles, mesh.triangles)


def test_obj_hair_polylines(tmp_path, make_grid, make_hair, rng, transform):
    mesh, hair = make_grid(6, 7), make_hair(rng, 5)
    path = write_obj(tmp_path / "h.obj", mesh, transform=transform, strands=hair)
    lines = path.read_text().splitlines()
    polylines = [[int(i) for i in line.split()[1:]] for line in lines if line.startswith("l ")]
    assert [len(p) for p in polylines] == hair.counts.tolist()
    assert polylines[0][0] == mesh.n_vertices + 1 and polylines[-1][-1] == mesh.n_vertices + len(hair.points)
    vertices = np.array([line.split()[1:] for line in lines if line.startswith("v ")], float)
    assert np.allclose(vertices[mesh.n_vertices :], transform.apply(hair.points), atol=1e-8)
    back = read_obj(path)  # the mesh reader keeps the faces (the lines are not faces)
    assert np.array_equal(back.triangles, mesh.triangles)
    assert "newmtl hair" in (tmp_path / "h.mtl").read_text()
