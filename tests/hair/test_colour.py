"""Colour per strand: sampled from the photo where the strand lies (the hair's own pixels count
more than the skin between hairs), written as COLOR_0 on the GLB's lines (valid for the Khronos
validator) and as displayColor on the USD curves."""

from __future__ import annotations

import numpy as np
import pygltflib
from gltf_validator import validate_gltf

from lifelike.hair.colour import srgb_to_linear, strand_colours
from lifelike.io.gltf import write_glb
from lifelike.io.scene import CharacterExport
from lifelike.io.usd import write_usd
from lifelike.types import Mesh, Strands

RED, WHITE, SKIN, DARK = (0.75, 0.2, 0.1), (0.95, 0.95, 0.92), (0.8, 0.6, 0.5), (0.1, 0.08, 0.06)


def _photo():
    img = np.zeros((60, 90, 3), np.float32)
    img[:, :30] = RED
    img[:, 30:60] = WHITE
    img[:, 60:] = SKIN
    img[::4, 60:] = DARK  # dark hairs every 4th row over the skin
    return img


def _strands():
    pts, counts = [], []
    for x0 in (10.0, 40.0, 70.0):
        for y0 in (8.0, 20.0, 33.0):
            pts.append(np.column_stack([np.linspace(x0, x0 + 12, 13), np.full(13, y0), np.zeros(13)]))
            counts.append(13)
    p = np.vstack(pts)
    return Strands(p, np.array(counts), np.full(len(p), 0.5), np.zeros(len(counts), np.int64))


def test_colours_follow_the_photo_and_prefer_the_hairs():
    img, s = _photo(), _strands()
    col = strand_colours(img, s)
    assert np.allclose(col[:3], srgb_to_linear(RED), atol=1e-3)
    assert np.allclose(col[3:6], srgb_to_linear(WHITE), atol=1e-3)
    # Over skin with dark hairs on rows 8, 20 and 32: the hair pixels pull the colour dark.
    hair = np.zeros(img.shape[:2], bool)
    hair[::4, 60:] = True
    on_hair = strand_colours(img, s, hair)[6:8]
    assert np.allclose(on_hair, srgb_to_linear(DARK), atol=1e-3)
    plain = strand_colours(img, s)[8]  # row 33 is skin
    assert np.allclose(plain, srgb_to_linear(SKIN), atol=1e-3)


def _mesh():
    yy, xx = np.mgrid[0:10, 0:10].astype(float)
    v = np.column_stack([xx.ravel() * 9, yy.ravel() * 6, np.zeros(100)])
    idx = np.arange(100).reshape(10, 10)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tri = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    n = np.tile([0.0, 0.0, -1.0], (100, 1))
    return Mesh(v, tri, n, np.column_stack([xx.ravel() / 9, 1 - yy.ravel() / 9]))


def test_glb_and_usd_carry_the_colours(tmp_path):
    img, s = _photo(), _strands()
    s = Strands(s.points, s.counts, s.widths, s.region, colors=strand_colours(img, s))
    path = write_glb(tmp_path / "c.glb", CharacterExport(_mesh(), strands=s))
    assert validate_gltf(path)["issues"]["numErrors"] == 0
    gltf = pygltflib.GLTF2().load(str(path))
    prim = gltf.meshes[1].primitives[0]
    assert prim.mode == pygltflib.LINES and prim.attributes.COLOR_0 is not None
    acc = gltf.accessors[prim.attributes.COLOR_0]
    assert acc.type == "VEC3" and acc.count == len(s.points)
    blob = gltf.binary_blob()
    view = gltf.bufferViews[acc.bufferView]
    data = np.frombuffer(blob, np.float32, acc.count * 3, view.byteOffset + (acc.byteOffset or 0)).reshape(-1, 3)
    assert np.allclose(data, np.repeat(s.colors, s.counts, axis=0), atol=1e-6)

    from pxr import Usd, UsdGeom

    usd = tmp_path / "c.usda"
    write_usd(usd, CharacterExport(_mesh(), strands=s))
    stage = Usd.Stage.Open(str(usd))
    curves = [UsdGeom.BasisCurves(p) for p in stage.Traverse() if p.IsA(UsdGeom.BasisCurves)]
    colours = np.array(curves[0].GetDisplayColorPrimvar().Get())
    assert curves[0].GetDisplayColorPrimvar().GetInterpolation() == UsdGeom.Tokens.uniform
    assert np.allclose(colours, s.colors, atol=1e-6)


def test_many_points_are_sampled():
    # More points than an OpenCV map may have rows (32767).
    img = _photo()
    n = 5000
    pts = np.column_stack([np.tile(np.linspace(10, 22, 10), n), np.full(10 * n, 8.0), np.zeros(10 * n)])
    s = Strands(pts, np.full(n, 10), np.full(10 * n, 0.5), np.zeros(n, np.int64))
    assert np.allclose(strand_colours(img, s), srgb_to_linear(RED), atol=1e-3)
