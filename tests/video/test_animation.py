"""Head motion in every output of a performance: GLB root rotation channel (valid glTF), UsdSkel
root joint samples in animation.usda, the preview's turned head; and the one-euro smoothing."""

from dataclasses import replace

import numpy as np
import pytest
from gltf_validator import issues, validate_gltf
from scipy.spatial.transform import Rotation

from lifelike.video.performance import Performance

C = np.diag([1.0, -1.0, -1.0])  # image space <-> export space


@pytest.fixture(scope="module")
def rig():
    from lifelike.rig.templates import default_template

    full = default_template("arkit")
    keep = [full.names.index(n) for n in ("jawOpen", "eyeBlinkLeft")]
    return replace(full, names=("jawOpen", "eyeBlinkLeft"), deltas=full.deltas[keep])


def _turning(f=12):
    """A performance whose head turns 0 -> 40 degrees of export-space yaw while the jaw opens."""
    yaw = np.linspace(0.0, 40.0, f)
    export = Rotation.from_euler("y", yaw[:, None], degrees=True).as_matrix()
    w = np.stack([np.linspace(0, 1, f), np.zeros(f)], 1)
    return Performance(weights=w, names=("jawOpen", "eyeBlinkLeft"), head_rotations=C @ export @ C,
                       times=np.arange(f) / 30.0, indices=np.arange(f), neutral_index=0,
                       lost=np.zeros(0, np.int64), residual=np.zeros(f)), export


def test_glb_carries_the_head_rotation_about_the_head_centre(rig, tmp_path):
    import pygltflib

    from lifelike.video.animation import write_animation_glb

    perf, export = _turning()
    path = write_animation_glb(tmp_path / "animation.glb", rig, perf)
    assert issues(validate_gltf(path), 0) == []
    gltf = pygltflib.GLTF2().load(str(path))
    (anim,) = gltf.animations
    paths = {(c.target.node, c.target.path) for c in anim.channels}
    root = gltf.scenes[0].nodes[0]
    assert {(root, "rotation"), (root, "translation")} <= paths and any(p == "weights" for _, p in paths)

    def keys(path_name):
        channel = next(c for c in anim.channels if c.target.path == path_name)
        acc = gltf.accessors[anim.samplers[channel.sampler].output]
        view = gltf.bufferViews[acc.bufferView]
        data = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
        return np.frombuffer(data, np.float32).reshape(acc.count, -1)

    quats, shifts = keys("rotation"), keys("translation")
    np.testing.assert_allclose(Rotation.from_quat(quats).as_matrix(), export, atol=1e-5)
    centre = rig.rest.vertices.mean(axis=0)
    moved = np.einsum("fij,j->fi", export, centre) + shifts
    np.testing.assert_allclose(moved, np.broadcast_to(centre, moved.shape), atol=1e-5)  # turns about itself


def test_usd_animates_the_root_joint(rig, tmp_path):
    from pxr import Usd, UsdSkel

    from lifelike.io.usd import TIME_CODES_PER_SECOND
    from lifelike.video.animation import write_animation_usd

    perf, export = _turning()
    path = write_animation_usd(tmp_path / "animation.usda", rig, perf)
    stage = Usd.Stage.Open(str(path))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/performance/Animation"))
    rotations = anim.GetRotationsAttr()
    assert rotations.GetNumTimeSamples() == len(perf.times)
    last = rotations.Get(float(perf.times[-1] * TIME_CODES_PER_SECOND))[0]
    quat = [*last.GetImaginary(), last.GetReal()]
    np.testing.assert_allclose(Rotation.from_quat(quat).as_matrix(), export[-1], atol=1e-5)
    assert anim.GetTranslationsAttr().GetNumTimeSamples() == len(perf.times)
    weights = anim.GetBlendShapeWeightsAttr().Get(float(perf.times[-1] * TIME_CODES_PER_SECOND))
    assert list(anim.GetBlendShapesAttr().Get()) == ["jawOpen", "eyeBlinkLeft"] and weights[0] == pytest.approx(1.0)


def test_preview_shows_the_turned_head(rig, tmp_path):
    from PIL import Image

    from lifelike.video.preview import performance_sheet
    from lifelike.video.reader import VideoFrames

    perf, _ = _turning(6)
    frames = VideoFrames(pixels=np.zeros((6, 48, 64, 3), np.uint8), times=perf.times, indices=perf.indices, fps=30.0)
    rows = np.array([0, 5])
    turned = np.asarray(Image.open(performance_sheet(tmp_path / "a.png", frames, perf, rig, rows=rows)))
    frontal = np.asarray(Image.open(performance_sheet(tmp_path / "b.png", frames, perf, rig, rows=rows, head=False)))
    half = turned.shape[1] // 2  # first column: no turn (yaw 0) -> same; second: yaw 40 -> differs
    bottom = slice(turned.shape[0] // 2, int(turned.shape[0] * 0.92))
    assert np.abs(turned[bottom, :half].astype(int) - frontal[bottom, :half]).mean() < 0.5
    assert np.abs(turned[bottom, half:].astype(int) - frontal[bottom, half:]).mean() > 3


def test_one_euro_removes_jitter_and_follows_a_step():
    from lifelike.video.smoothing import OneEuro, one_euro, smooth_rotations

    rng = np.random.default_rng(0)
    t = np.arange(120) / 30.0
    truth = np.where(t < 2.0, 0.1, 0.8)[:, None]
    noisy = truth + rng.normal(0, 0.03, truth.shape)
    out = one_euro(noisy, t, OneEuro(min_cutoff=1.5, beta=1.0))
    still = (t > 0.5) & (t < 1.9) | (t > 2.6)
    assert np.std(out[still] - truth[still]) < 0.5 * np.std(noisy[still] - truth[still])
    assert abs(out[np.searchsorted(t, 2.3), 0] - 0.8) < 0.1  # within 0.3 s of the step
    # a gap restarts the filter: the first frame after it is kept as it is
    gap = np.r_[t[:60], t[60:] + 2.0]
    np.testing.assert_array_equal(one_euro(noisy, gap, OneEuro(1.5, 1.0))[60], noisy[60])
    # rotations: a steady 30-degree yaw with jitter comes out closer to the truth
    jitter = Rotation.from_rotvec(rng.normal(0, 0.02, (120, 3))) * Rotation.from_euler("y", 30, degrees=True)
    smooth = Rotation.from_matrix(smooth_rotations(jitter.as_matrix(), t))
    target = Rotation.from_euler("y", 30, degrees=True)
    before = (jitter * target.inv()).magnitude()[30:].mean()
    after = (smooth * target.inv()).magnitude()[30:].mean()
    assert after < 0.6 * before
