"""Performance capture: weight solve, alignment, Live Link CSV, and the shared talking video."""

import csv
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lifelike.errors import TemplateError
from lifelike.video.livelink import LIVE_LINK_HEADER, head_angles, write_live_link_csv
from lifelike.video.performance import Performance, align_to_neutral, solve_weights


def test_bounded_solve_recovers_known_weights_and_smooths():
    rng = np.random.default_rng(0)
    k, m, f = 12, 478, 80
    basis = rng.normal(size=(k, m, 3)) * 0.01
    t = np.linspace(0, 1, f)
    truth = np.clip(np.stack([0.5 + 0.5 * np.sin(2 * np.pi * (t * (j % 3 + 1) + j / k)) for j in range(k)], 1), 0, 1)
    truth[:, ::3] = 0.0  # some channels stay at rest
    targets = np.einsum("fk,kmi->fmi", truth, basis)
    noisy = targets + rng.normal(scale=0.004, size=targets.shape)
    rough = solve_weights(basis, noisy, smoothness=0.0, ridge=1e-4)
    smooth = solve_weights(basis, noisy, smoothness=0.5, ridge=1e-4)
    assert rough.min() >= 0 and rough.max() <= 1
    assert np.abs(smooth - truth).mean() < 0.02
    assert np.abs(np.diff(smooth, axis=0)).mean() < np.abs(np.diff(rough, axis=0)).mean()
    assert np.abs(smooth - truth).mean() <= np.abs(rough - truth).mean()


def test_alignment_ignores_the_moving_mouth():
    rng = np.random.default_rng(1)
    neutral = rng.normal(size=(478, 3)) * [60, 70, 30]
    rot = Rotation.from_euler("yxz", [[20, -10, 5]], degrees=True).as_matrix()
    frame = neutral.copy()
    frame[:60] += [0, 25, 5]  # a jaw drop on 60 points
    points = 1.3 * frame @ rot[0].T + [300, 200, 0]
    aligned, r = align_to_neutral(points[None], neutral)
    np.testing.assert_allclose(r[0], rot[0], atol=2e-3)
    np.testing.assert_allclose(aligned[0, 60:], neutral[60:], atol=0.5)
    assert np.linalg.norm(aligned[0, :60] - neutral[:60], axis=1).mean() > 20


def _performance(names, weights, rotations):
    f = weights.shape[0]
    return Performance(weights=weights, names=tuple(names), head_rotations=rotations, times=np.arange(f) / 30.0,
                       indices=np.arange(f), neutral_index=0, lost=np.zeros(0, np.int64), residual=np.zeros(f))


def test_live_link_csv_layout(tmp_path):
    names = ["jawOpen", "mouthSmileLeft", "eyeBlink_R", "customShape"]
    w = np.array([[0.5, 0.25, 1.0, 0.7], [0.0, 0.1, 0.0, 0.2]])
    yaw = Rotation.from_euler("y", [[0.0], [0.3]]).as_matrix()
    c = np.diag([1.0, -1.0, -1.0])
    perf = _performance(names, w, c @ yaw @ c)  # image-space rotations of a pure export-space yaw
    path = write_live_link_csv(tmp_path / "take.csv", perf)
    rows = list(csv.reader(path.open()))
    assert tuple(rows[0]) == LIVE_LINK_HEADER and len(rows[0]) == 63
    assert rows[0][2] == "EyeBlinkLeft" and rows[0][53] == "TongueOut" and rows[0][54] == "HeadYaw"
    col = {n: i for i, n in enumerate(rows[0])}
    assert rows[1][1] == "61"
    assert float(rows[1][col["JawOpen"]]) == 0.5 and float(rows[1][col["MouthSmileLeft"]]) == 0.25
    assert float(rows[1][col["EyeBlinkRight"]]) == 1.0 and float(rows[1][col["EyeBlinkLeft"]]) == 0.0
    assert rows[1][0] == "00:00:00:00.000" and rows[2][0] == "00:00:00:01.000"
    assert float(rows[2][col["HeadYaw"]]) == pytest.approx(0.3, abs=1e-5)
    assert float(rows[2][col["HeadPitch"]]) == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(head_angles(perf.head_rotations)[1], [0.3, 0, 0], atol=1e-9)


def test_shared_video_performance(shared_video, test_rig, tmp_path):
    from lifelike.video.animation import write_animation_glb
    from lifelike.video.performance import capture_performance
    from lifelike.video.reader import read_video
    from lifelike.video.sfm import rest_shape_from_video
    from lifelike.video.tracking import track_landmarks

    sys_path = __import__("sys").path
    frames = read_video(shared_video, step=2, end=9.0)
    tracks = track_landmarks(frames)
    assert tracks.tracked.mean() > 0.5 and tracks.segment_mask().sum() >= 20
    # Rest shape by SfM on the longest one-person segment.
    rec = rest_shape_from_video(frames, tracks=tracks, max_frames=20)
    assert rec.selection.neutral[rec.reference]
    assert np.isfinite(rec.mesh.vertices).all() and rec.mesh.n_triangles > 1000
    assert rec.photo.pixels.shape == (480, 640, 3)
    # Drive a small rig (a few ARKit units of the default head) with the performer.
    rig, rl = test_rig(("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight"))
    perf = capture_performance(tracks, rig, rig_lm=rl, sparsity=0.05)
    in_segment = int(tracks.segment_mask().sum())
    assert perf.weights.shape[1] == 5 and 0.8 * in_segment <= perf.weights.shape[0] <= in_segment
    # every frame of the clip is either solved or reported as skipped, never both
    assert perf.indices.size + perf.lost.size == frames.n_frames
    assert not np.intersect1d(perf.indices, perf.lost).size
    assert perf.weights.std(axis=0).max() > 0.02  # the weights move
    smile = perf.weights[:, 1:3].mean(axis=1)
    assert smile.max() > 0.2  # the performer smiles in this clip
    path = write_animation_glb(tmp_path / "anim.glb", rig, perf)
    write_live_link_csv(tmp_path / "anim.csv", perf)
    sys_path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
    from gltf_validator import validate_gltf

    report = validate_gltf(path)
    assert report["issues"]["numErrors"] == 0


def test_synthetic_performance_recovers_known_weights(test_rig):
    """The default head animated with known weights, rendered under head motion, tracked and solved
    on the same rig: brows included, with the shapes that look like them to the detector."""
    from lifelike.video.performance import capture_performance
    from lifelike.testing.video import performance_weights, render_performance
    from lifelike.video.tracking import track_landmarks

    names = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight", "browInnerUp",
             "browDownLeft", "browDownRight", "browOuterUpLeft", "browOuterUpRight", "noseSneerLeft",
             "noseSneerRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight")
    rig, rl = test_rig(names)
    truth = performance_weights(names, 40, np.random.default_rng(3))
    angles = np.stack([10 * np.sin(np.linspace(0, 4, 40)), 5 * np.cos(np.linspace(0, 3, 40))], 1)
    rotations = Rotation.from_euler("yx", angles, degrees=True).as_matrix()
    tracks = track_landmarks(render_performance(rig, truth, rotations))
    assert tracks.tracked.all()
    # small head motion: the near-frontal pose residuals only
    assert rl.pose_residuals is not None and rl.pose_residuals.shape == (48, 478, 3)
    perf = capture_performance(tracks, rig, rig_lm=rl, pose_model="near")
    est = perf.weights
    moving = [j for j in range(len(names)) if truth[:, j].std() > 0.1]
    assert {1, 2, 3, 6, 7} <= set(moving)  # this seed smiles, blinks and frowns
    for j in moving:
        assert np.corrcoef(est[:, j], truth[:, j])[0, 1] > 0.9, names[j]
    # Without the detector's pose residuals, head turns read as expressions (measured: MAE 0.064 vs
    # 0.032, browDownRight correlation 0.91 vs 0.99).
    plain = capture_performance(tracks, rig, rig_lm=rl, pose_noise=None, pose_model="near").weights
    assert np.abs(est - truth).mean() < 0.05 < np.abs(plain - truth).mean()
    # Head rotation relative to the neutral frame follows the rendered yaw (export-space yaw).
    from lifelike.video.livelink import head_angles

    got = np.degrees(head_angles(perf.head_rotations)[:, 0])
    want = angles[:, 0] - angles[np.flatnonzero(perf.indices == perf.neutral_index)[0], 0]
    assert np.corrcoef(got, want)[0, 1] > 0.9


def test_rig_landmarks_are_cached_per_rig(tmp_path, monkeypatch):
    """The second request for the same rig reads the measured basis back (no renderings); a rig
    whose blendshape changed is measured anew; a rig with fewer shapes has the measurement's
    ``select``."""
    import lifelike.video.calibration as calibration
    import lifelike.video.performance as performance
    from lifelike.rig.templates import default_template

    full = default_template("arkit")
    keep = [full.names.index(n) for n in ("jawOpen", "eyeBlinkLeft")]
    rig = replace(full, names=("jawOpen", "eyeBlinkLeft"), deltas=full.deltas[keep])
    first = performance.rig_landmarks(rig, pose_samples=2, wide_step=120, cache=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def no_renderings(*args, **kwargs):
        raise AssertionError("measured again")

    monkeypatch.setattr(calibration, "_measure_rig_landmarks", no_renderings)
    again = performance.rig_landmarks(rig, pose_samples=2, wide_step=120, cache=tmp_path)
    assert again.names == first.names
    for a, b in ((again.rest, first.rest), (again.deltas, first.deltas), (again.pose_residuals, first.pose_residuals)):
        np.testing.assert_array_equal(a, b)
    monkeypatch.undo()
    # a smaller rig measured on its own gets what the bigger one's measurement holds for its shapes
    # (and the blink measured under head turns too: yaw -60, 0, 60, at both weights, with the rest)
    alone = performance.rig_landmarks(replace(rig, names=("eyeBlinkLeft",), deltas=rig.deltas[1:]), pose_samples=2,
                                      wide_step=120, posed_shapes=("eyeBlinkLeft", "mouthX"), posed_step=60,
                                      posed_extent=(60.0, 0.0), cache=False)
    chosen = first.select(("eyeBlinkLeft",))
    assert chosen.names == alone.names == ("eyeBlinkLeft",)
    for a, b in ((chosen.deltas, alone.deltas), (chosen.pose_residuals, alone.pose_residuals),
                 (chosen.wide_residuals, alone.wide_residuals), (chosen.rest, alone.rest)):
        np.testing.assert_allclose(a, b, atol=1e-9)
    # frontally the posed blink is the basis; the frontal pose is among the measured ones
    assert alone.posed_names == ("eyeBlinkLeft",) and alone.posed_deltas.shape[1:] == (1, 478, 3)
    n = alone.posed_rotations.shape[0]
    assert 2 <= n <= 3 and alone.posed_deltas.shape[0] == n
    facing = np.linalg.norm(alone.posed_rotations - np.diag([1.0, -1.0, -1.0]), axis=(1, 2))  # Y-up rig -> image
    frontal = alone.posed_deltas[np.argmin(facing), 0]
    assert facing.min() < 0.05
    assert (frontal * alone.deltas[0]).sum() / np.linalg.norm(frontal) / np.linalg.norm(alone.deltas[0]) > 0.9
    with pytest.raises(TemplateError, match="no blendshape browDownLeft") as refused:
        first.select(("jawOpen", "browDownLeft"))
    assert refused.value.parameters == ("names",)
    changed = replace(rig, deltas=rig.deltas * np.array([0.5, 1.0])[:, None, None])
    half = performance.rig_landmarks(changed, pose_samples=2, wide_step=120, cache=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 2
    # half the jaw, measured: the basis is the detector's slope per unit weight, so it shrinks
    jaw, jaw_before = np.linalg.norm(half.deltas[0]), np.linalg.norm(first.deltas[0])
    assert 0.35 * jaw_before < jaw < 0.7 * jaw_before


def test_a_neutral_head_turning_60_degrees_reads_neutral(test_rig):
    """The rig at rest turning through +-55 degrees of yaw and +-25 of pitch: with the wide pose
    calibration every weight stays <= 0.1 at every frame; with the near-frontal one only, head
    turns read as frowns and smiles (measured: near-only max 0.37)."""
    from lifelike.video.performance import capture_performance
    from lifelike.testing.video import render_performance
    from lifelike.video.tracking import track_landmarks

    names = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight", "browDownLeft",
             "browDownRight", "mouthFrownLeft", "mouthFrownRight")
    rig, rl = test_rig(names)
    n = rl.wide_residuals.shape[0]  # a 10 x 6 grid; the detector loses the face at a few corners
    assert 50 <= n <= 60 and rl.wide_residuals.shape == (n, 478, 3) and rl.wide_rotations.shape == (n, 3, 3)
    f = 16
    angles = np.stack([np.linspace(-55, 55, f), 25 * np.sin(np.linspace(0, 2 * np.pi, f))], 1)
    rotations = Rotation.from_euler("yx", angles, degrees=True).as_matrix()
    tracks = track_landmarks(render_performance(rig, np.zeros((f, len(names))), rotations))
    assert tracks.tracked.all()
    wide = capture_performance(tracks, rig, rig_lm=rl, smooth=False)
    near = capture_performance(tracks, rig, rig_lm=rl, smooth=False, pose_model="near")
    assert wide.weights.shape[0] >= f - 1
    assert wide.weights.max() <= 0.1 < near.weights.max()
