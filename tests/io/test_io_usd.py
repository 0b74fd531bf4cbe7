"""USD: read back with usd-core; UsdSkel baking moves skin and hair by the blendshape offsets."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from PIL import Image

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdShade, UsdSkel  # noqa: E402

from lifelike.io.scene import CharacterExport, MorphAnimation, MorphTargets  # noqa: E402
from lifelike.io.usd import write_usd  # noqa: E402


@pytest.fixture
def rig(tmp_path, make_grid, make_targets, make_hair, rng, transform):
    mesh = make_grid(20, 24, rng, shuffle=True)
    shapes = make_targets(mesh.n_vertices, 8, rng, moving=30)
    shapes["everything"] = rng.normal(size=(mesh.n_vertices, 3))
    hair = make_hair(rng, 12)
    shapes["hair_only"] = np.zeros((mesh.n_vertices, 3))  # a shape that moves the hair alone
    hair_shapes = {"shape_01": rng.normal(size=hair.points.shape), "hair_only": rng.normal(size=hair.points.shape)}
    maps = tmp_path / "maps"
    maps.mkdir()
    for name in ("photo", "normal", "displacement"):
        Image.fromarray((rng.uniform(size=(24, 20, 3)) * 255).astype(np.uint8)).save(maps / f"{name}.png")
    return CharacterExport(
        mesh,
        transform=transform,
        texture_file=maps / "photo.png",
        normal_map_file=maps / "normal.png",
        displacement_file=maps / "displacement.png",
        displacement_scale=0.002,
        displacement_bias=-0.001,
        rig=MorphTargets.of(shapes),
        strands=hair,
        strand_deltas=np.stack([hair_shapes.get(name, np.zeros(hair.points.shape)) for name in shapes]),
        animation=MorphAnimation(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), ("shape_01",)),
    )


def _bake_one(path, name):
    """Weight 1 on ``name`` (0 on the rest), bake with UsdSkel, return (face points, hair points)."""
    stage = Usd.Stage.Open(str(path))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/character/Animation"))
    names = list(anim.GetBlendShapesAttr().Get())
    weights = anim.GetBlendShapeWeightsAttr()
    weights.Clear()
    weights.Set([1.0 if n == name else 0.0 for n in names])
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(0)
    assert UsdSkel.BakeSkinning(stage.Traverse())
    face = np.array(UsdGeom.Mesh(stage.GetPrimAtPath("/character/face")).GetPointsAttr().Get(0))
    hair = np.array(UsdGeom.BasisCurves(stage.GetPrimAtPath("/character/hair")).GetPointsAttr().Get(0))
    return face, hair


def test_usda_reads_back(tmp_path, rig):
    export = rig
    mesh = export.mesh
    tf = export.transform
    path = write_usd(tmp_path / "character.usda", export)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Y"
    assert stage.GetDefaultPrim().IsA(UsdSkel.Root)
    face = UsdGeom.Mesh(stage.GetPrimAtPath("/character/face"))
    assert np.allclose(np.array(face.GetPointsAttr().Get()), tf.apply(mesh.vertices), atol=1e-7)
    assert np.array_equal(np.array(face.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), mesh.triangles)
    st = UsdGeom.PrimvarsAPI(face).GetPrimvar("st")
    assert st.GetInterpolation() == "vertex" and np.allclose(np.array(st.Get()), mesh.uv, atol=1e-7)
    binding = UsdSkel.BindingAPI(face.GetPrim())
    assert list(binding.GetBlendShapesAttr().Get()) == list(export.targets())
    shape = UsdSkel.BlendShape(stage.GetPrimAtPath("/character/face/shape_03"))
    moved = np.flatnonzero(np.linalg.norm(export.targets()["shape_03"], axis=1) > 0)
    assert np.array_equal(np.array(shape.GetPointIndicesAttr().Get()), moved)  # sparse
    assert np.allclose(np.array(shape.GetOffsetsAttr().Get()), tf.apply_offsets(export.targets()["shape_03"][moved]), atol=1e-9)
    dense = UsdSkel.BlendShape(stage.GetPrimAtPath("/character/face/everything"))
    assert not dense.GetPointIndicesAttr().HasAuthoredValue() and len(dense.GetOffsetsAttr().Get()) == mesh.n_vertices

    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/character/hair"))
    hair = export.strands
    assert curves.GetTypeAttr().Get() == "linear"
    assert np.array_equal(np.array(curves.GetCurveVertexCountsAttr().Get()), hair.counts)
    assert curves.GetWidthsInterpolation() == "vertex"
    assert np.allclose(np.array(curves.GetWidthsAttr().Get()), tf.apply_lengths(hair.widths), atol=1e-10)
    assert np.array_equal(np.array(UsdGeom.PrimvarsAPI(curves).GetPrimvar("region").Get()), hair.region)

    surface = UsdShade.Material(stage.GetPrimAtPath("/character/Looks/skin")).ComputeSurfaceSource()[0]
    sources = {name: surface.GetInput(name).GetConnectedSources()[0][0].source.GetPrim().GetName() for name in ("diffuseColor", "normal", "displacement")}
    assert sources == {"diffuseColor": "diffuseTexture", "normal": "normalTexture", "displacement": "displacementTexture"}
    texture = UsdShade.Shader(stage.GetPrimAtPath("/character/Looks/skin/displacementTexture"))
    assert texture.GetInput("file").Get().path == "./maps/displacement.png"
    assert tuple(texture.GetInput("scale").Get()) == pytest.approx((0.002,) * 4)


def test_baking_moves_skin_and_hair_by_the_offsets(tmp_path, rig):
    export = rig
    mesh = export.mesh
    tf = export.transform
    path = write_usd(tmp_path / "character.usda", export)
    face, hair = _bake_one(path, "shape_01")
    expected = tf.apply(mesh.vertices + export.targets()["shape_01"])
    assert np.abs(face - expected).max() < 1e-6
    assert np.abs(hair - tf.apply(export.strands.points + export.strand_targets()["shape_01"])).max() < 1e-6
    face, hair = _bake_one(path, "hair_only")  # a hair-only shape leaves the skin alone
    assert np.abs(face - tf.apply(mesh.vertices)).max() < 1e-7
    assert np.abs(hair - tf.apply(export.strands.points + export.strand_targets()["hair_only"])).max() < 1e-6


def test_animation_time_samples(tmp_path, rig):
    export = rig
    stage = Usd.Stage.Open(str(write_usd(tmp_path / "a.usda", export)))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/character/Animation"))
    names = list(anim.GetBlendShapesAttr().Get())
    assert names == list(export.names) and names[-1] == "hair_only"
    weights = anim.GetBlendShapeWeightsAttr()
    assert weights.GetTimeSamples() == [0.0, 24.0] and stage.GetEndTimeCode() == 24.0
    assert weights.Get(12.0)[names.index("shape_01")] == pytest.approx(0.5)


def test_usdz_and_determinism(tmp_path, rig):
    export = rig
    mesh = export.mesh
    digests = set()
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        path = write_usd(tmp_path / folder / "c.usdz", export)
        digests.add(hashlib.md5(path.read_bytes()).hexdigest())
    assert len(digests) == 1
    stage = Usd.Stage.Open(str(tmp_path / "a" / "c.usdz"))
    assert len(UsdGeom.Mesh(stage.GetPrimAtPath("/character/face")).GetPointsAttr().Get()) == mesh.n_vertices
    texture = UsdShade.Shader(stage.GetPrimAtPath("/character/Looks/skin/diffuseTexture")).GetInput("file").Get()
    assert texture.resolvedPath.endswith("photo.png]")  # packed inside the archive
    first = write_usd(tmp_path / "d.usda", export).read_bytes()
    assert first == write_usd(tmp_path / "d.usda", export).read_bytes()
    left = [p for folder in (tmp_path, tmp_path / "a") for p in folder.iterdir() if p.name.startswith(".")]
    assert not left  # no temporaries left


def test_usd_validators_find_no_error(tmp_path, rig):
    """usd-core's own validators (UsdValidation: schema types, shaders, skel bindings, packaging)."""
    validation = pytest.importorskip("pxr.UsdValidation")
    export = rig
    context = validation.ValidationContext(validation.ValidationRegistry().GetOrLoadAllValidators())
    for suffix in (".usda", ".usdz"):
        stage = Usd.Stage.Open(str(write_usd(tmp_path / f"v{suffix}", export)))
        errors = [e for e in context.Validate(stage) if e.GetType() == validation.ValidationErrorType.Error]
        assert errors == [], [e.GetMessage() for e in errors[:3]]


def test_read_usd_returns_what_was_written(tmp_path, rig):
    from lifelike.io.formats import read_mesh
    from lifelike.io.usd import read_usd

    export = rig
    mesh = export.mesh
    tf = export.transform
    for suffix in (".usda", ".usdz"):
        scene = read_usd(write_usd(tmp_path / f"r{suffix}", export), require_targets=True)
        assert np.allclose(scene.mesh.vertices, tf.apply(mesh.vertices), atol=1e-7)
        assert np.array_equal(scene.mesh.triangles, mesh.triangles) and np.allclose(scene.mesh.uv, mesh.uv, atol=1e-7)
        assert list(scene.morph_targets) == list(export.targets())
        for name, delta in export.targets().items():
            assert np.allclose(scene.morph_targets[name], tf.apply_offsets(delta), atol=1e-9)
        hair = export.strands
        assert np.array_equal(scene.strands.counts, hair.counts) and np.array_equal(scene.strands.region, hair.region)
        assert np.allclose(scene.strands.widths, tf.apply_lengths(hair.widths), atol=1e-9)
        assert np.allclose(scene.strand_morph_targets["hair_only"], tf.apply_offsets(export.strand_targets()["hair_only"]), atol=1e-8)
        assert scene.extras == {"metersPerUnit": 1.0, "upAxis": "Y"}
    assert read_mesh(tmp_path / "r.usda").n_vertices == mesh.n_vertices


def test_read_usd_quads_transforms_and_errors(tmp_path):
    from lifelike.errors import MeshInputError, TemplateError
    from lifelike.io.usd import read_usd

    stage = Usd.Stage.CreateInMemory()
    xform = UsdGeom.Xform.Define(stage, "/root")
    xform.AddTranslateOp().Set((1.0, 2.0, 3.0))
    quad = UsdGeom.Mesh.Define(stage, "/root/quad")
    quad.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)])
    quad.CreateFaceVertexCountsAttr([4])
    quad.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    path = tmp_path / "quad.usda"
    stage.GetRootLayer().Export(str(path))
    scene = read_usd(path)
    assert scene.mesh.triangles.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert np.allclose(scene.mesh.vertices[2], [2.0, 3.0, 3.0])  # the parent's translation applied
    with pytest.raises(TemplateError, match="no UsdSkel blendshapes"):
        read_usd(path, require_targets=True)
    (tmp_path / "bad.usda").write_text("#usda 1.0\ndef Mesh \"m\" {\n")
    with pytest.raises(MeshInputError, match="not a readable USD"):
        read_usd(tmp_path / "bad.usda")


@pytest.mark.parametrize("suffix", [".usda", ".usdz"])
def test_full_disk_leaves_no_usd(tmp_path, rig, monkeypatch, suffix):
    import errno

    from lifelike.errors import OutputError
    from lifelike.io import atomic

    export = rig

    def no_space(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", no_space)
    with pytest.raises(OutputError, match="disk is full"):
        write_usd(tmp_path / f"c{suffix}", export)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps"]  # no file, no temporary, no package folder
