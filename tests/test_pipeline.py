"""The whole pipeline on a real bearded photo: every stage ran, and skin and hair move together."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gltf_validator import issues, validate_gltf


def test_every_stage_ran(character):
    assert character.detail is not None and character.hair is not None and character.rig is not None
    assert character.hair.strands.n_strands > 50  # a full beard
    assert len(character.rig.names) >= 59  # 52 ARKit units + the thesis's 7
    assert {"smile", "surprise", "kiss", "pain", "angry", "sing", "sad"} <= set(character.rig.names)
    assert character.rig.deltas.shape == (len(character.rig.names), character.mesh.n_vertices, 3)
    assert character.strand_deltas.shape == (len(character.rig.names), len(character.hair.strands.points), 3)
    assert set(character.seconds) >= {"landmarks", "dense_mesh", "lighting", "detail", "hair", "rig"}


def _roots(strands):
    return np.concatenate([[0], np.cumsum(strands.counts)[:-1]]).astype(int)


def test_smile_moves_mouth_corners_and_moustache_roots_alike(character):
    from lifelike.hair import REGIONS

    rig, strands = character.rig, character.hair.strands
    k = rig.names.index("smile")
    skin = rig.deltas[k].astype(np.float64)
    hair = character.strand_deltas[k].astype(np.float64)
    roots = _roots(strands)
    # Every root that sits on its triangle moves exactly as the skin under it (barycentric).
    # (Beard below the jaw line grows beyond the face mesh; it rides rigidly on its nearest
    # triangle, which tests/rig/test_hair_follow.py checks.)
    corners = character.mesh.triangles[strands.root_triangle]
    under = np.einsum("sk,skd->sd", strands.root_barycentric, skin[corners])
    on_skin = np.linalg.norm(np.einsum("sk,skd->sd", strands.root_barycentric, character.mesh.vertices[corners])
                             - strands.points[roots], axis=1) < 1e-6 * character.landmarks.face_size
    assert on_skin.sum() > 20
    assert np.allclose(hair[roots][on_skin], under[on_skin], atol=1e-4 * character.landmarks.face_size)
    # The mouth corners move in a smile, and so do the moustache roots near them, by about as much.
    pixels = character.mesh.pixel.astype(float)
    moustache = np.flatnonzero(strands.region == REGIONS.index("moustache"))
    assert len(moustache) > 3
    for corner in (61, 291):
        near_vertices = np.linalg.norm(pixels - character.landmarks.points[corner, :2], axis=1) < 0.06 * character.landmarks.face_size
        corner_motion = np.linalg.norm(skin[near_vertices], axis=1).mean()
        assert corner_motion > 0.005 * character.landmarks.face_size
    root_xy = strands.points[roots[moustache], :2]
    near_corner = np.min([np.linalg.norm(root_xy - character.landmarks.points[c, :2], axis=1) for c in (61, 291)], axis=0)
    close = moustache[(near_corner < 0.08 * character.landmarks.face_size) & on_skin[moustache]]
    if len(close):
        skin_there = np.linalg.norm(under[close], axis=1)
        assert np.allclose(np.linalg.norm(hair[roots[close]], axis=1), skin_there, rtol=1e-3, atol=1e-6)


def test_strands_turn_with_their_skin(character):
    """Tips move differently from roots where the skin under them tilts (Eq. 5.1's Delta n)."""
    rig, strands = character.rig, character.hair.strands
    k = rig.names.index("jawOpen")
    hair = character.strand_deltas[k].astype(np.float64)
    roots = _roots(strands)
    tips = roots + strands.counts - 1
    moved = np.linalg.norm(hair[roots], axis=1) > 1e-3 * character.landmarks.face_size
    turned = np.linalg.norm(hair[tips] - hair[roots], axis=1) > 1e-4 * character.landmarks.face_size
    assert moved.sum() > 10 and (turned & moved).sum() > 0.5 * moved.sum()


def test_outputs_of_the_whole_pipeline(character_dir):
    import pygltflib

    result = json.loads((character_dir / "result.json").read_text())
    for role in ("glb", "usd", "face_glb", "obj", "ply", "head_png", "head_color", "normal_map", "displacement_map",
                 "wrinkles_picture", "hair_strands", "expressions_picture", "report"):
        assert (character_dir / result["files"][role]).is_file(), role
    assert result["files"]["glb"] == "character.glb" and result["files"]["face_glb"] == "face.glb"
    assert result["detail"]["nW"] >= 0 and "hairs_up" in result["hair"] and result["rig"]["blendshapes"] >= 59
    for name, extra in (("character.glb", {"eye_left", "eye_right", "teeth_upper", "teeth_lower", "tongue"}),
                        ("face.glb", {"coarse"})):
        report = validate_gltf(character_dir / name)
        assert issues(report, 0) == [], (name, issues(report, 0)[:3])
        gltf = pygltflib.GLTF2().load(str(character_dir / name))
        by_name = {m.name: m for m in gltf.meshes}
        skin = next(m for m in gltf.meshes if m.primitives[0].mode in (None, 4) and m.extras.get("targetNames"))
        names = skin.extras["targetNames"]
        assert len(names) == result["rig"]["blendshapes"] and "smile" in names, name
        hair = [m for m in gltf.meshes if m.primitives[0].mode == 1]
        assert hair and hair[0].extras["targetNames"] == names, name  # the same sliders move the hair
        assert extra <= set(by_name), (name, set(by_name))
        material = gltf.materials[gltf.meshes[0].primitives[0].material]
        assert material.normalTexture is not None and material.pbrMetallicRoughness.baseColorTexture is not None
    assert min(result["head"]["parts"].values()) > 0 and result["head"]["hair_follows"]


def test_usd_has_blendshapes_on_skin_and_hair(character_dir):
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(character_dir / "character.usdz"))
    shapes = [p for p in stage.Traverse() if p.IsA(UsdSkel.BlendShape)]
    curves = [p for p in stage.Traverse() if p.IsA(UsdGeom.BasisCurves)]
    assert curves and len(shapes) >= 2 * 59
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0


@pytest.mark.parametrize("name", ["report.html"])
def test_report_pictures_exist(character_dir, name):
    import re

    html = (character_dir / name).read_text()
    sources = re.findall(r"<img[^>]+src=[\"']([^\"']+)[\"']", html)
    assert len(sources) >= 8
    for src in sources:
        assert src.startswith("data:") or (character_dir / src).is_file(), src


def test_presets_write_the_head_but_fast():
    from lifelike.pipeline import ReconstructOptions, preset_options

    assert ReconstructOptions().head and preset_options().head and preset_options("best").head
    assert not preset_options("fast").head
    assert not preset_options("balanced", head=False).head  # --no-head / --output-face-only win


def test_the_character_and_its_options_are_typed():
    """Every field of Character and ReconstructOptions names a real type (the later stages' types
    are imported only for type checkers: resolved here with their modules)."""
    import typing

    from lifelike import pipeline
    from lifelike.detail import DetailOptions
    from lifelike.detail.recover import DetailResult
    from lifelike.hair.pipeline import HairOptions, HairResult
    from lifelike.head.output import Head
    from lifelike.rig.transfer import Rig

    later = dict(DetailOptions=DetailOptions, DetailResult=DetailResult, HairOptions=HairOptions,
                 HairResult=HairResult, Head=Head, Rig=Rig)
    character = typing.get_type_hints(pipeline.Character, localns=later)
    assert character["detail"] == DetailResult | None and character["hair"] == HairResult | None
    assert character["rig"] == Rig | None and character["head"] == Head | None
    options = typing.get_type_hints(pipeline.ReconstructOptions, localns=later)
    assert options["detail_options"] == DetailOptions | None and options["hair_options"] == HairOptions | None
    assert object not in {*character.values(), *options.values()}
