"""Shared fixtures of the rig tests: the ICT-FaceKit model from ../shared (skipped when absent)."""

from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
ICT_PATH = SHARED / "ict-facekit" / "ict_facekit_light.npz"


@pytest.fixture(scope="session")
def ict():
    if not ICT_PATH.is_file():
        pytest.skip(f"ICT-FaceKit model not found at {ICT_PATH} (the shared data folder is needed)")
    from lifelike.synthetic import load_ict

    return load_ict(ICT_PATH)


@pytest.fixture(scope="session")
def ict_face(ict):
    """(vertices, triangles, deltas (57, n, 3) float64, landmark vertex indices) of the face area."""
    n = ict.face_vertices
    return ict.neutral[:n], ict.face_triangles(), ict.expression_deltas[:, :n].astype(np.float64), ict.landmarks68
