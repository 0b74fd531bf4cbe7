"""The whole hair stage on a real bearded photo and on synthetic faces; strands into GLB and USD."""

from __future__ import annotations

import numpy as np
import pytest

from shared_data import PHOTOS, shared

from lifelike.hair import REGIONS, HairOptions, grow_hair
from lifelike.hair.cards import hair_cards
from lifelike.hair.pictures import save_pictures
from lifelike.testing.hair import face_hair_scene
from lifelike.hair.zones import BEARD, EYEBROW, EYELASH, MOUSTACHE, hair_zones
from lifelike.types import Photo


@pytest.fixture(scope="module")
def face071():
    from lifelike.face.coarse import grid_mesh, pixel_surface
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.io.images import load_photo

    photo = load_photo(shared(PHOTOS / "071.jpg"))
    lm = detect_landmarks(photo)
    masks = face_masks(lm, (photo.height, photo.width))
    surface = pixel_surface(lm, masks, (photo.height, photo.width))
    mesh = grid_mesh(surface, stride=4)
    return photo, lm, masks, surface, mesh


@pytest.fixture(scope="module")
def grown(face071):
    photo, lm, masks, surface, mesh = face071
    return grow_hair(photo, lm, masks, surface, mesh, rng=np.random.default_rng(0))


def test_strands_sit_on_the_beard_and_brows(face071, grown):
    photo, lm, masks, surface, mesh = face071
    s = grown.strands
    assert s.counts.sum() == s.points.shape[0] == s.widths.shape[0]
    assert grown.counts["beard"] > 200 and grown.counts["eyebrow"] > 10
    assert grown.counts["low"] + grown.counts["up"] == s.n_strands
    # Roots lie in their zones (or were slid onto the eyelid), and the strands' points stay on
    # the hair zones: they do not wander over bare skin (forehead, nose, cheeks above the beard).
    zones = grown.zones.label
    pts = np.round(s.points[:, :2]).astype(int)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < photo.width) & (pts[:, 1] >= 0) & (pts[:, 1] < photo.height)
    lab = np.full(len(pts), -1)
    lab[inside] = zones[pts[inside, 1], pts[inside, 0]]
    grown_zone = np.repeat(s.region, s.counts)
    for region in (BEARD, EYEBROW):
        sel = grown_zone == region
        on = np.isin(lab[sel], [BEARD, MOUSTACHE] if region == BEARD else [EYEBROW])
        assert on.mean() > 0.85, REGIONS[region]
    # Beard hair grows away from the nose tip (the root is the end nearer to it, Eq. 3.6).
    roots = s.points[np.concatenate([[0], np.cumsum(s.counts)[:-1]])]
    tips = s.points[np.cumsum(s.counts) - 1]
    beard = s.region == BEARD
    nose = lm.points[1, :2]
    farther = np.linalg.norm(tips[beard, :2] - nose, axis=1) > np.linalg.norm(roots[beard, :2] - nose, axis=1)
    assert farther.mean() > 0.9
    # Widths taper to zero at every tip; roots are attached to the mesh.
    assert np.all(s.widths[np.cumsum(s.counts) - 1] == 0)
    assert np.all(s.root_triangle >= 0) and np.allclose(s.root_barycentric.sum(axis=1), 1)


def test_same_seed_same_strands(face071, grown):
    from lifelike.hair.pipeline import detect_hairs

    photo, lm, masks, surface, mesh = face071
    # Also: a detection reused (as the pipeline does after the detail stage) changes nothing.
    earlier = detect_hairs(photo.pixels, lm, masks)
    again = grow_hair(photo, lm, masks, surface, mesh, rng=np.random.default_rng(0),
                      options=HairOptions(n_jobs=2), detection=earlier)
    assert "orientation" not in again.seconds
    np.testing.assert_array_equal(again.strands.points, grown.strands.points)
    np.testing.assert_array_equal(again.strands.region, grown.strands.region)


def test_bald_synthetic_face_has_no_hair(face071):
    photo, lm, masks, surface, mesh = face071
    scene = face_hair_scene(lm, masks, surface.normals, np.random.default_rng(2), bald=True)
    # Default options: the template lash rows need lashes in the photo, and a bare face shows none.
    res = grow_hair(Photo(scene.image), lm, masks, surface, rng=np.random.default_rng(0))
    assert res.strands.n_strands == 0
    # Forced (no evidence needed), the rows are the only strands: nothing was detected.
    rows = grow_hair(Photo(scene.image), lm, masks, surface, rng=np.random.default_rng(0),
                     options=HairOptions(lash_min_evidence=0.0))
    assert rows.strands.n_strands == 2 * (120 + 60)
    assert np.all(rows.strand_set.region == EYELASH) and rows.strand_set.added.all()


def test_full_lash_rows_on_the_lids(face071, grown):
    from lifelike.hair.attach import SurfaceSampler
    from lifelike.hair.lashes import eyelid_splines

    photo, lm, masks, surface, mesh = face071
    lids = eyelid_splines(lm, SurfaceSampler(surface, 0.12 * lm.face_size))
    assert lids.valid.all()
    st = grown.strand_set
    lash = st.region == EYELASH
    which, t, dist = lids.closest(st.roots[lash, :2])
    # Roots sit on the lid splines; every lid carries a full row (upper 120, lower 60 by default).
    assert dist.max() < 0.5
    per_lid = np.bincount(which, minlength=4)
    np.testing.assert_array_equal(per_lid, [60, 120, 60, 120])
    # Lashes grow out of the eye (tips on the lid's outer side), toward the camera, and stay off
    # the eye opening.
    s = grown.strands
    starts = np.concatenate([[0], np.cumsum(s.counts)[:-1]])
    roots, tips = s.points[starts[lash]], s.points[starts[lash] + s.counts[lash] - 1]
    assert np.all(s.counts[lash] == HairOptions().lash_segments + 1)
    out = lids.outward_at(which, t)
    assert np.mean(np.sum((tips[:, :2] - roots[:, :2]) * out, axis=1) > 0) > 0.97
    assert np.mean(tips[:, 2] < roots[:, 2]) > 0.9
    import cv2

    pts = lm.points[:, :2]
    from lifelike.face.landmarks import LEFT_LOWER_EYELID, LEFT_UPPER_EYELID, RIGHT_LOWER_EYELID, RIGHT_UPPER_EYELID

    inside = np.zeros((photo.height, photo.width), np.uint8)
    for up, low in ((RIGHT_UPPER_EYELID, RIGHT_LOWER_EYELID), (LEFT_UPPER_EYELID, LEFT_LOWER_EYELID)):
        poly = np.vstack([pts[up], pts[low][::-1]])
        cv2.fillPoly(inside, [np.round(poly).astype(np.int32)], 1)
    inside = cv2.erode(inside, np.ones((3, 3), np.uint8))
    lash_pts = np.concatenate([s.points[a + 1: a + c, :2] for a, c in zip(starts[lash], s.counts[lash])])
    xy = np.round(lash_pts).astype(int)
    assert inside[xy[:, 1], xy[:, 0]].mean() < 0.03
    # Lengths: upper lashes longer than lower ones, both a fraction of the eye's width.
    length = st.length[lash]
    upper = lids.upper[which]
    assert np.median(length[upper]) > 1.4 * np.median(length[~upper])
    assert 0.1 < np.median(length[upper]) / lids.eye_width.mean() < 0.4


def test_planted_beard_is_found(face071):
    photo, lm, masks, surface, mesh = face071
    scene = face_hair_scene(lm, masks, surface.normals, np.random.default_rng(3), n_beard=300, n_brow=40)
    res = grow_hair(Photo(scene.image), lm, masks, surface, rng=np.random.default_rng(0),
                    options=HairOptions(densify=False))
    planted = len(scene.strands_2d)
    found = res.counts["beard"] + res.counts["moustache"] + res.counts["eyebrow"]
    assert 0.7 * planted < found < 1.2 * planted


def test_glasses_found_only_on_glasses(photo_paths):
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.io.images import load_photo

    for name, expected in (("050", True), ("016", True), ("071", False), ("028", False)):
        photo = load_photo(photo_paths[name])
        lm = detect_landmarks(photo)
        zones = hair_zones(lm, face_masks(lm, (photo.height, photo.width)), pixels=photo.pixels)
        assert zones.has_glasses == expected, name


def test_pictures_and_summary(tmp_path, face071, grown):
    photo, lm, masks, surface, mesh = face071
    paths = save_pictures(grown, photo.pixels, tmp_path, surface_depth=surface.depth)
    assert set(paths) == {"M", "O", "H", "traces", "strands", "side"}
    from PIL import Image

    img = np.asarray(Image.open(paths["strands"]))
    assert img.shape[:2] == (photo.height, photo.width)
    summary = grown.summary()
    assert summary["hairs_low"].startswith(str(grown.counts["low"]))
    assert set(summary["seconds"]) >= {"orientation", "tracing", "fitting", "realism"}


def test_strands_open_in_glb_and_usd(tmp_path, face071, grown):
    from gltf_validator import issues, validate_gltf
    from pygltflib import GLTF2

    from lifelike.io.gltf import write_glb
    from lifelike.io.scene import CharacterExport
    from lifelike.io.units import export_transform

    photo, lm, masks, surface, mesh = face071
    tf = export_transform(lm)
    path = write_glb(tmp_path / "hair.glb", CharacterExport(mesh, transform=tf, strands=grown.strands))
    report = validate_gltf(path)
    assert report["issues"]["numErrors"] == 0, issues(report, 0)[:5]
    gltf = GLTF2().load(str(path))
    modes = [p.mode for m in gltf.meshes for p in m.primitives]
    assert 1 in modes  # LINES
    pxr = pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    from lifelike.io.usd import write_usd

    usd = write_usd(tmp_path / "hair.usda", CharacterExport(mesh, transform=tf, strands=grown.strands))
    stage = Usd.Stage.Open(str(usd))
    curves = [UsdGeom.BasisCurves(p) for p in stage.Traverse() if p.IsA(UsdGeom.BasisCurves)]
    assert len(curves) == 1
    counts = np.array(curves[0].GetCurveVertexCountsAttr().Get())
    np.testing.assert_array_equal(counts, grown.strands.counts)
    widths = np.array(curves[0].GetWidthsAttr().Get())
    assert widths.shape[0] == grown.strands.points.shape[0]
    del pxr


def test_hair_cards_of_real_strands(tmp_path, face071, grown):
    from gltf_validator import issues, validate_gltf

    from lifelike.io.gltf import write_glb
    from lifelike.io.scene import CharacterExport
    from lifelike.io.units import export_transform

    cards = hair_cards(grown.strands, min_width=0.2)
    assert cards.n_vertices == 2 * grown.strands.points.shape[0]
    assert np.isfinite(cards.vertices).all()
    path = write_glb(tmp_path / "cards.glb", CharacterExport(cards, transform=export_transform(face071[1])))
    report = validate_gltf(path)
    assert report["issues"]["numErrors"] == 0, issues(report, 0)[:5]


def test_hair_blobs_on_wrinkles_are_removed(face071):
    from lifelike.hair.pipeline import detect_hairs

    photo, lm, masks, surface, mesh = face071
    import cv2

    plain = detect_hairs(photo.pixels, lm, masks)
    shape = (photo.height, photo.width)
    # Furrow-like wrinkle bands along some of the beard's traces remove those hairs; a wrinkle map
    # marking the whole brow area as adjusted does not remove the brows.
    beard = [p for p, r in zip(plain.traces, plain.region) if r == BEARD]
    chosen = beard[::8]
    wr = np.zeros(shape, np.uint8)
    cv2.polylines(wr, [np.round(p).astype(np.int32) for p in chosen], False, 1, 5)
    wrinkles = wr.astype(bool)
    wrinkles |= cv2.dilate((plain.zones.label == EYEBROW).astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool)
    cleaned = detect_hairs(photo.pixels, lm, masks, wrinkle_mask=wrinkles)
    n_plain, n_clean = np.sum(plain.region == BEARD), np.sum(cleaned.region == BEARD)
    assert n_plain > 100
    # A band removes the blob its trace belongs to when the band covers about the blob's size; a
    # trace whose blob is larger survives, so well under all of the chosen go (measured: 45-70%).
    assert n_plain - 2.5 * len(chosen) <= n_clean <= n_plain - 0.4 * len(chosen)
    assert np.sum(cleaned.region == EYEBROW) == np.sum(plain.region == EYEBROW)
