"""A transferred Rig opens in GLB and USD with its named blendshapes; rig files load as templates."""

import numpy as np
import pytest

from lifelike.rig.remesh import resample_surface
from lifelike.rig.templates import template_from_arrays, template_from_file
from lifelike.rig.transfer import transfer_expressions
from lifelike.types import Mesh

NAMES = ["jawOpen", "mouthSmile_L", "eyeBlink_R", "browInnerUp_L"]


@pytest.fixture(scope="module")
def rig(ict, ict_face):
    v, t, d, lm = ict_face
    idx = [list(ict.expression_names).index(n) for n in NAMES]
    tpl = template_from_arrays(v, t, NAMES, d[idx], v[lm])
    mesh, _, _ = resample_surface(v, t, 6000)
    # An image-space target (y down, z away, pixels), as the pipeline makes them.
    target = Mesh(mesh.vertices * np.array([40.0, -40.0, -40.0]) + np.array([500.0, 500.0, 0.0]), mesh.triangles)
    return transfer_expressions(tpl, target, v[lm] * np.array([40.0, -40.0, -40.0]) + np.array([500.0, 500.0, 0.0]))


def test_glb_has_the_named_morph_targets(tmp_path, rig):
    from gltf_validator import validate_gltf

    from lifelike.io.gltf import read_glb, write_glb
    from lifelike.io.scene import CharacterExport

    path = write_glb(tmp_path / "rig.glb", CharacterExport(rig.rest, rig=rig))
    scene = read_glb(path)
    assert list(scene.morph_targets) == NAMES
    for k, name in enumerate(NAMES):
        assert np.allclose(scene.morph_targets[name], rig.deltas[k], atol=1e-3 * np.abs(rig.deltas[k]).max())
    report = validate_gltf(path)
    assert report["issues"]["numErrors"] == 0


def test_usd_blendshapes_bake(tmp_path, rig):
    from pxr import Usd, UsdGeom, UsdSkel

    from lifelike.io.scene import CharacterExport
    from lifelike.io.usd import read_usd, write_usd

    path = write_usd(tmp_path / "rig.usda", CharacterExport(rig.rest, rig=rig))
    scene = read_usd(path, require_targets=True)
    assert list(scene.morph_targets) == NAMES
    stage = Usd.Stage.Open(str(path))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    names = list(anim.GetBlendShapesAttr().Get())
    assert names == NAMES
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    rest = np.array(mesh.GetPointsAttr().Get())
    weights = anim.GetBlendShapeWeightsAttr()
    weights.Clear()
    weights.Set([1.0 if n == "jawOpen" else 0.0 for n in names])
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(0)
    assert UsdSkel.BakeSkinning(stage.Traverse())
    baked = np.array(mesh.GetPointsAttr().Get(0))
    # Baking weight 1 on jawOpen moves the points by exactly that blendshape's offsets.
    assert np.allclose(baked - rest, scene.morph_targets["jawOpen"], atol=1e-4 * np.abs(baked).max())
    assert np.abs(baked - rest).max() > 0


def test_rig_files_load_as_templates(tmp_path, ict, ict_face):
    from lifelike.io.gltf import write_glb
    from lifelike.io.scene import CharacterExport, MorphTargets
    from lifelike.io.usd import write_usd

    v, t, d, lm = ict_face
    targets = {n: d[list(ict.expression_names).index(n)] for n in NAMES}
    export = CharacterExport(Mesh(v, t), rig=MorphTargets.of(targets))
    for path in (write_glb(tmp_path / "t.glb", export), write_usd(tmp_path / "t.usda", export)):
        tpl = template_from_file(path, landmarks=v[lm])
        assert tpl.names == tuple(NAMES)
        scale = np.linalg.norm(tpl.rest.vertices[lm[45]] - tpl.rest.vertices[lm[36]]) / np.linalg.norm(v[lm[45]] - v[lm[36]])
        assert np.allclose(np.abs(tpl.deltas).max(axis=(1, 2)), scale * np.abs(np.stack(list(targets.values()))).max(axis=(1, 2)), rtol=1e-3)
