"""lifelike refine (anyone's mesh gains the photo's wrinkles) and lifelike transfer (any mesh gets
the template's blendshapes), end to end through the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from gltf_validator import issues, validate_gltf

CLI = [sys.executable, "-m", "lifelike.cli"]


@pytest.fixture(scope="module")
def old_man(tmp_path_factory, photo_paths):
    import cv2

    folder = tmp_path_factory.mktemp("refine")
    image = cv2.resize(cv2.imread(str(photo_paths["028"])), (600, 600), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(folder / "old man.jpg"), image)
    return folder / "old man.jpg"


def test_refine_puts_the_wrinkles_on_the_users_own_vertices(old_man, tmp_path):
    from lifelike.face.coarse import smooth_coarse_mesh
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.io.images import load_photo
    from lifelike.io.formats import read_mesh
    from lifelike.io.obj import write_obj

    # "Someone else's" coarse reconstruction, aligned with the photo, in image pixels.
    user = smooth_coarse_mesh(detect_landmarks(load_photo(old_man)), subdivisions=3)
    write_obj(tmp_path / "user.obj", user)
    out = tmp_path / "refined"
    done = subprocess.run([*CLI, "refine", str(old_man), "--mesh", str(tmp_path / "user.obj"), "-o", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    refined, original = read_mesh(out / "refined.obj"), read_mesh(tmp_path / "user.obj")
    assert refined.n_vertices == user.n_vertices and np.array_equal(refined.triangles, original.triangles)
    moved = np.linalg.norm(refined.vertices - original.vertices, axis=1)
    summary = json.loads((out / "result.json").read_text())
    # OBJ text rounds to its printed precision: "moved" is more than rounding.
    assert abs(summary["vertices_moved"] - int((moved > 1e-3).sum())) < 0.05 * user.n_vertices
    assert (moved > 0.5).sum() > 100  # pixels: the furrows moved hundreds of vertices
    assert summary["detail"]["nW"] > 0 and summary["detail"]["E_wri"] < summary["detail"]["E_wri_coarse"]
    assert (out / "maps" / "displacement.png").is_file() and (out / "maps" / "normal.png").is_file()


def test_refine_with_a_camera_sidecar(old_man, tmp_path):
    from lifelike.face.coarse import smooth_coarse_mesh
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.io.images import load_photo
    from lifelike.io.formats import read_mesh
    from lifelike.io.obj import write_obj
    from lifelike.io.units import export_transform
    from lifelike.types import Mesh

    landmarks = detect_landmarks(load_photo(old_man))
    user = smooth_coarse_mesh(landmarks, subdivisions=2)
    transform = export_transform(landmarks)
    metres = Mesh(transform.apply(user.vertices), user.triangles)
    write_obj(tmp_path / "metres.obj", metres)
    (tmp_path / "metres.obj.camera.json").write_text(json.dumps(
        {"export_scale_m_per_px": transform.scale, "export_origin_px": transform.origin.tolist()}))
    out = tmp_path / "refined"
    done = subprocess.run([*CLI, "refine", str(old_man), "--mesh", str(tmp_path / "metres.obj"), "-o", str(out), "-q"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    refined = read_mesh(out / "refined.obj")
    shift = np.linalg.norm(refined.vertices - read_mesh(tmp_path / "metres.obj").vertices, axis=1)
    assert 0 < shift.max() < 0.01  # metres: millimetre wrinkles, in the file's own units


def test_transfer_rigs_any_mesh_file(tmp_path, character):
    from lifelike.face.coarse import grid_mesh
    from lifelike.io.obj import write_obj
    from lifelike.io.units import export_transform

    mesh = grid_mesh(character.surface, stride=4)
    write_obj(tmp_path / "face.obj", mesh, transform=export_transform(character.landmarks))
    out = tmp_path / "rig"
    done = subprocess.run([*CLI, "transfer", "--target", str(tmp_path / "face.obj"), "-o", str(out),
                           "--expressions", "thesis7", "-q"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "result.json").read_text())
    assert summary["blendshapes"] == 7 and "smile" in summary["names"]
    assert len(list((out / "expressions").glob("*.obj"))) == 8  # neutral + 7
    report = validate_gltf(out / "rig.glb")
    assert issues(report, 0) == []


def test_reconstruct_a_video_uses_its_rest_shape(tmp_path):
    from shared_data import VIDEO, shared

    out = tmp_path / "video"
    done = subprocess.run([*CLI, "reconstruct", str(shared(VIDEO)), "-o", str(out), "--no-wrinkles", "--no-hair",
                           "--no-expressions", "-q"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    result = json.loads((out / "result.json").read_text())
    assert "#frame" in result["input"]["path"] and result["mesh"]["vertices"] > 5000
    assert any("reference frame" in w for w in result["warnings"])  # which frame, what was left out


def test_animate_drives_a_rig_from_the_shared_video(tmp_path, character):
    from shared_data import VIDEO, shared

    from lifelike.face.coarse import grid_mesh
    from lifelike.io.obj import write_obj
    from lifelike.io.units import export_transform
    from lifelike.jobs import transfer_job

    write_obj(tmp_path / "face.obj", grid_mesh(character.surface, stride=6), transform=export_transform(character.landmarks))
    transfer_job(tmp_path / "face.obj", tmp_path / "rig", expressions="thesis7")
    out = tmp_path / "anim"
    # a 15-degree pose grid: a quarter of the calibration renderings; nothing below depends on its density
    done = subprocess.run([*CLI, "animate", str(shared(VIDEO)), "--rig", str(tmp_path / "rig" / "rig.glb"), "-o", str(out),
                           "--step", "3", "--pose-step", "15", "-q"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "result.json").read_text())
    assert summary["frames"] > 10 and "Tang" in summary["credit"]
    header = (out / "animation.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["Timecode", "BlendShapeCount"] and "JawOpen" in header and "EyeBlinkLeft" in header
    assert issues(validate_gltf(out / "animation.glb"), 0) == []
    assert (out / "animation.usda").is_file()
    assert summary["smoothed"] is True and 0.3 < summary["found_fraction"] <= 1.0 and summary["pose_step"] == 15
    _assert_preview_pairs_frames_with_posed_heads(out / "preview.png")


def _assert_preview_pairs_frames_with_posed_heads(path):
    """What a person checks on preview.png: a row of video frames over a row of rendered heads, the
    heads lit skin on the dark render background, posed differently from column to column."""
    import cv2

    sheet = cv2.imread(str(path))[..., ::-1].astype(np.float64)
    inked = (sheet < 200).any(axis=2)  # the white page between tiles has no ink
    rows = np.flatnonzero(inked.mean(axis=1) > 0.5)
    top, bottom = rows[rows < sheet.shape[0] / 2], rows[rows > sheet.shape[0] / 2]
    assert top.size > 50 and bottom.size > 50, "two rows of tiles"
    heads = sheet[bottom[0]:bottom[-1] + 1]
    columns = np.flatnonzero(inked[bottom[0]:bottom[-1] + 1].mean(axis=0) > 0.9)
    starts = columns[np.r_[True, np.diff(columns) > 1]]
    ends = columns[np.r_[np.diff(columns) > 1, True]]
    tiles = [heads[:, a:b + 1] for a, b in zip(starts, ends) if b - a > 40]
    assert len(tiles) >= 3, f"one rendered head per shown frame, found {len(tiles)}"
    size = min(t.shape[1] for t in tiles)
    for tile in tiles:
        h, w = tile.shape[:2]
        centre, corner = tile[h // 3:2 * h // 3, w // 3:2 * w // 3], tile[:h // 8, :w // 8]
        r, g, b = centre.reshape(-1, 3).mean(axis=0)
        assert r > g > b and r > 120, "the head is skin-coloured and lit"
        assert corner.mean() < 60, "the render background is dark"
    diffs = [np.abs(a[:, :size] - b[:, :size]).mean() for a, b in zip(tiles, tiles[1:])]
    assert max(diffs) > 1.0, "the heads are posed by the performance, not one still"


def test_a_mesh_outside_the_photo_names_the_camera_parameter():
    """The library names ``camera``; the CLI writes it as ``--camera``."""
    from types import SimpleNamespace

    from lifelike.cli import _message
    from lifelike.errors import MeshInputError
    from lifelike.jobs import _check_overlap
    from lifelike.types import Mesh

    mesh = Mesh(vertices=np.array([[500.0, 500.0, 0.0], [501.0, 500.0, 0.0], [500.0, 501.0, 0.0]]),
                triangles=np.array([[0, 1, 2]]))
    with pytest.raises(MeshInputError, match="only 0% of the mesh falls inside the 100x80 photo") as refused:
        _check_overlap(mesh, SimpleNamespace(width=100, height=80), "scan.obj")
    assert refused.value.parameters == ("camera",) and str(refused.value).endswith("matrix as camera")
    assert _message(refused.value).endswith("matrix as --camera")
