"""Files other tools import: dense morph targets on request, USD that usd-core's own checker passes.

Runs on matplotlib's bundled Grace Hopper portrait (no shared data needed).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pygltflib import GLTF2

from usd_check import usd_problems

from lifelike.pipeline import ReconstructOptions, reconstruct

OPTIONS = ReconstructOptions(stride=4, wrinkles=False, hair=False, expressions="thesis7")


@pytest.fixture(scope="module")
def character():
    import matplotlib.cbook

    return reconstruct(Path(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)), OPTIONS)


def _morph_accessors(path: Path) -> list:
    gltf = GLTF2().load(str(path))
    mesh = gltf.meshes[0]
    return [gltf.accessors[target["POSITION"]] for primitive in mesh.primitives for target in (primitive.targets or [])]


def test_dense_morphs_for_importers_without_sparse_accessors(character, tmp_path):
    sparse_result = character.save(tmp_path / "sparse")
    dense_character = replace(character, options=replace(character.options, dense_morphs=True))
    dense_result = dense_character.save(tmp_path / "dense")
    sparse, dense = _morph_accessors(tmp_path / "sparse" / "character.glb"), _morph_accessors(tmp_path / "dense" / "character.glb")
    assert len(sparse) == len(dense) == 7
    assert any(a.sparse is not None for a in sparse)  # the default: sparse where that is smaller
    assert all(a.sparse is None and a.bufferView is not None for a in dense)
    assert dense_result["options"]["dense_morphs"] is True and sparse_result["options"]["dense_morphs"] is False

    from pxr import Usd, UsdGeom, UsdSkel

    for name in ("sparse", "dense"):
        path = tmp_path / name / "character.usdz"
        assert usd_problems(path) == [], name
    stage = Usd.Stage.Open(str(tmp_path / "dense" / "character.usdz"))
    shapes = [UsdSkel.BlendShape(p) for p in stage.Traverse() if p.IsA(UsdSkel.BlendShape)]
    assert len(shapes) == 7
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1  # the head as one mesh, skin and helpers together
    n = len(meshes[0].GetPointsAttr().Get())
    assert n == len(character.head.wrap.mesh.vertices)
    assert all(not s.GetPointIndicesAttr().HasAuthoredValue() and len(s.GetOffsetsAttr().Get()) == n for s in shapes)


def test_dense_and_sparse_glb_morphs_decode_to_the_same_deltas(character, tmp_path):
    """A dense file is only a different storage: every target's decoded deltas agree."""
    from lifelike.io.gltf import read_glb

    character.save(tmp_path / "sparse")
    replace(character, options=replace(character.options, dense_morphs=True)).save(tmp_path / "dense")
    a, b = read_glb(tmp_path / "sparse" / "character.glb"), read_glb(tmp_path / "dense" / "character.glb")
    assert list(a.morph_targets) == list(b.morph_targets)
    for name in a.morph_targets:
        np.testing.assert_allclose(a.morph_targets[name], b.morph_targets[name], atol=1e-6)


def test_the_usd_validators_do_find_problems(tmp_path):
    """The check above is live: a stage without its up axis and units, a skeleton binding outside a SkelRoot."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.CreateNew(str(tmp_path / "bare.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/Face")
    UsdSkel.BindingAPI.Apply(mesh.GetPrim()).CreateBlendShapesAttr(["smile"])  # no skeleton, no targets
    stage.GetRootLayer().Save()
    names = {problem.split(":")[0] for problem in usd_problems(tmp_path / "bare.usda")}
    assert {"MissingUpAxisMetadata", "MissingMetersPerUnitMetadata", "InvalidSkelBindingAPIApply"} <= names
