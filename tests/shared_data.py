"""Where the test data lives: ``$LIFELIKE_TEST_DATA``, else ``../shared/data`` beside the checkout.

The data (CC0 portraits, the LPS scan, a talking-face video, ICT-FaceKit) is never copied into the
repository. Without it the tests that read it are skipped, all under one summary line (see
``tests/conftest.py``); under ``CI=true`` they fail instead, since CI must run them.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("LIFELIKE_TEST_DATA") or REPO.parent / "shared" / "data").resolve()
PHOTOS = SHARED_DATA / "photos"
ICT_NPZ = SHARED_DATA / "ict-facekit" / "ict_facekit_light.npz"
CANONICAL_NPZ = SHARED_DATA / "mediapipe-canonical" / "mediapipe_canonical.npz"
VIDEO = SHARED_DATA / "video" / "openmpf_new_face_video-90.mp4"

#: The one reason every skip for missing data gives, so that pytest folds them into one line.
MISSING = (f"needs the shared test data (photos, ICT-FaceKit, video) at {SHARED_DATA}: "
           "set LIFELIKE_TEST_DATA=/path/to/data to point at it")


def shared(path: Path) -> Path:
    """Return ``path``, or skip the test when the shared data is absent (a failure under CI=true)."""
    if not path.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"{path} is missing: CI must have the shared test data "
                        "(../shared/data beside the checkout, or LIFELIKE_TEST_DATA)", pytrace=False)
        pytest.skip(MISSING)
    return path
