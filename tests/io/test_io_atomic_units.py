"""Atomic writes (no partial files, OSError -> OutputError) and the export units (63 mm)."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from lifelike.errors import OutputError
from lifelike.io import atomic, obj, ply
from lifelike.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text
from lifelike.io.units import AXES_ONLY, export_transform
from lifelike.types import Landmarks


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir())


def test_atomic_write_replaces_only_on_success(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write_text(target, "first\n")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed midway")
    assert target.read_text() == "first\n"  # the old file is untouched
    assert _leftovers(tmp_path) == ["a.txt"]  # and no temporary file is left
    atomic_write_bytes(target, b"second")
    assert target.read_bytes() == b"second"
    assert oct(target.stat().st_mode & 0o777) != oct(0o600)  # not mkstemp's private mode


@pytest.mark.parametrize("code, fix", [(errno.ENOSPC, "disk is full"), (errno.EACCES, "permission"), (errno.EROFS, "read-only")])
def test_writer_failing_midway_leaves_no_file(tmp_path, monkeypatch, code, fix, make_grid):
    calls = {"n": 0}
    real = obj._lines

    def failing(*args):  # the disk fills up after the vertex lines
        calls["n"] += 1
        if calls["n"] > 1:
            raise OSError(code, os.strerror(code))
        return real(*args)

    monkeypatch.setattr(obj, "_lines", failing)
    target = tmp_path / "mesh.obj"
    with pytest.raises(OutputError) as info:
        obj.write_obj(target, make_grid(10, 10))
    message = str(info.value)
    assert str(target) in message and fix in message and "\n" not in message
    assert not target.exists()
    assert all(not name.startswith(".mesh.") for name in _leftovers(tmp_path))


def test_replace_failure_maps_to_output_error(tmp_path, monkeypatch, make_grid):
    def no_space(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", no_space)
    with pytest.raises(OutputError, match="disk is full"):
        ply.write_ply(tmp_path / "m.ply", make_grid(5, 5))
    assert _leftovers(tmp_path) == []


def test_missing_folder_is_an_output_error(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        atomic_write_text(tmp_path / "nope" / "a.txt", "x")


def _face_points(rng, left=(400.0, 500.0, 30.0), right=(463.0, 505.0, 34.0)):
    points = rng.uniform(300, 600, size=(478, 3))
    points[468], points[473] = left, right
    return points


def test_export_transform_scales_interocular_to_63_mm(rng):
    points = _face_points(rng)
    tf = export_transform(Landmarks(points, np.zeros(4), 1.0))
    out = tf.apply(points)
    assert np.linalg.norm(out[468] - out[473]) == pytest.approx(0.063, rel=1e-12)
    centre = 0.5 * (out.min(axis=0) + out.max(axis=0))
    assert np.allclose(centre, 0.0, atol=1e-12)  # the head at the origin
    assert np.allclose(tf.invert(out), points)
    homogeneous = np.column_stack([points, np.ones(len(points))]) @ tf.matrix.T
    assert np.allclose(homogeneous[:, :3], out)


def test_export_axes_are_y_up_and_face_toward_plus_z(rng):
    tf = export_transform(_face_points(rng))
    top, bottom = tf.apply([[0, 0, 0]])[0], tf.apply([[0, 10, 0]])[0]
    near, far = tf.apply([[0, 0, -10]])[0], tf.apply([[0, 0, 10]])[0]
    assert top[1] > bottom[1]  # image row 0 is up
    assert near[2] > far[2]  # closer to the camera = toward +Z
    assert np.isclose(np.linalg.det(tf.matrix[:3, :3]), tf.scale**3)  # a proper rotation: winding kept
    assert np.allclose(tf.apply_vectors([[0, 0, -1.0]]), [[0, 0, 1.0]])  # camera-facing normal -> +Z
    assert np.allclose(AXES_ONLY.apply([[1.0, 2.0, 3.0]]), [[1.0, -2.0, -3.0]])


@pytest.mark.parametrize("n, left, right", [(468, (33, 133), (362, 263)), (68, (36, 39), (42, 45))])
def test_export_transform_without_iris_uses_eye_corners(rng, n, left, right):
    points = rng.uniform(0, 100, size=(n, 3))
    tf = export_transform(points, interocular_mm=60.0)
    out = tf.apply(points)
    eye_l, eye_r = out[list(left)].mean(axis=0), out[list(right)].mean(axis=0)
    assert np.linalg.norm(eye_l - eye_r) == pytest.approx(0.060)


@pytest.mark.parametrize("points", [np.zeros((10, 3)), np.full((478, 3), np.nan), np.zeros((478, 3))])
def test_export_transform_rejects_bad_landmarks(points):
    with pytest.raises(ValueError):
        export_transform(points)


def test_interocular_63_mm_on_a_real_photo(photo_paths):
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.io.images import load_photo

    landmarks = detect_landmarks(load_photo(photo_paths["028"]))
    out = export_transform(landmarks).apply(landmarks.points)
    assert np.linalg.norm(out[468] - out[473]) * 1000 == pytest.approx(63.0, abs=1e-9)
    # the whole face is then a human size: 10-30 cm across its landmarks
    assert 0.10 < np.linalg.norm(np.ptp(out, axis=0)) < 0.30
    assert out[1, 2] > out[234, 2]  # the nose tip is in front of the cheek's edge (toward +Z)
