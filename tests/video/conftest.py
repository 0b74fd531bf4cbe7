from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
VIDEO = SHARED / "video" / "openmpf_new_face_video-90.mp4"
ICT = SHARED / "ict-facekit" / "ict_facekit_light.npz"


@pytest.fixture(scope="session")
def shared_video() -> Path:
    if not VIDEO.is_file():
        pytest.skip(f"shared video not found at {VIDEO} (the ../shared data folder is absent)")
    return VIDEO


@pytest.fixture(scope="session")
def ict_model():
    if not ICT.is_file():
        pytest.skip(f"ICT-FaceKit model not found at {ICT} (the ../shared data folder is absent)")
    from lifelike.synthetic import load_ict

    return load_ict(ICT)
