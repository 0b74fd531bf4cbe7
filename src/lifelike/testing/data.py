"""Where the shared test data lives, for the tests and the benchmarks alike.

The data (CC0 portraits, the LPS scan, a talking-face video, ICT-FaceKit) is never copied into the
repository: it sits in ``../shared/data`` beside the checkout, or wherever ``$LIFELIKE_TEST_DATA``
points.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["SharedData", "shared_data"]


@dataclass(frozen=True)
class SharedData:
    """The shared data folder and the files the tests and benchmarks read from it."""

    root: Path

    @property
    def photos(self) -> Path:
        """The labelled CC0 portraits (``labels.jsonl`` beside them)."""
        return self.root / "photos"

    @property
    def ict_npz(self) -> Path:
        return self.root / "ict-facekit" / "ict_facekit_light.npz"

    @property
    def canonical_npz(self) -> Path:
        return self.root / "mediapipe-canonical" / "mediapipe_canonical.npz"

    @property
    def video(self) -> Path:
        return self.root / "video" / "openmpf_new_face_video-90.mp4"


def shared_data(checkout: Path) -> SharedData:
    """``$LIFELIKE_TEST_DATA`` if set, else ``shared/data`` beside the ``checkout`` folder."""
    root = os.environ.get("LIFELIKE_TEST_DATA") or Path(checkout).parent / "shared" / "data"
    return SharedData(Path(root).resolve())
