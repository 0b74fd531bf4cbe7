"""Where the test data lives: ../shared/data beside the checkout (never copied into the repo)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()
PHOTOS = SHARED_DATA / "photos"
ICT_NPZ = SHARED_DATA / "ict-facekit" / "ict_facekit_light.npz"
CANONICAL_NPZ = SHARED_DATA / "mediapipe-canonical" / "mediapipe_canonical.npz"
VIDEO = SHARED_DATA / "video" / "openmpf_new_face_video-90.mp4"


def shared(path: Path) -> Path:
    """Return ``path``, or skip the test when ../shared is absent (a failure under CI=true)."""
    if not path.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"{path} is missing: CI must have ../shared beside the checkout")
        pytest.skip(f"{path} not found (tests read ../shared/data beside the checkout)")
    return path
