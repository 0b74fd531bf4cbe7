from dataclasses import replace
from pathlib import Path

import pytest

from shared_data import VIDEO, shared

#: The blendshapes the video tests drive: mouth, eyes and brows, the ones that look alike to the
#: detector, and the frowns a head turn is misread as.
TEST_SHAPES = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight", "browInnerUp",
               "browDownLeft", "browDownRight", "browOuterUpLeft", "browOuterUpRight", "noseSneerLeft",
               "noseSneerRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
               "mouthFrownLeft", "mouthFrownRight")


@pytest.fixture(scope="session")
def shared_video() -> Path:
    return shared(VIDEO)


@pytest.fixture(scope="session")
def test_rig():
    """``test_rig(names) -> (rig, rig_lm)``: the default head with only the blendshapes ``names``
    (of :data:`TEST_SHAPES`) and its landmark basis. The basis of all :data:`TEST_SHAPES` is
    measured once for every video test, never read from an older cache: the 48 near-frontal pose
    residuals and a 15-degree pose grid (about 60 renderings; the default 5-degree grid is
    benchmarked, ``benchmarks/performance.py``). Each test takes ``RigLandmarks.select``, the
    same measurement as for its smaller rig, without measuring again."""
    from lifelike.rig.templates import default_template
    from lifelike.video.calibration import rig_landmarks

    full = default_template("arkit")

    def sub_rig(names):
        return replace(full, names=tuple(names), deltas=full.deltas[[full.names.index(n) for n in names]])

    measured = rig_landmarks(sub_rig(TEST_SHAPES), cache=False, wide_step=15)
    return lambda names: (sub_rig(names), measured.select(names))
