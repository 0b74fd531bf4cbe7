"""Shared fixtures of the rig tests: the ICT-FaceKit model from the shared data (skipped when absent)."""

import numpy as np
import pytest


@pytest.fixture(scope="session")
def ict(ict_model):
    return ict_model


@pytest.fixture(scope="session")
def ict_face(ict):
    """(vertices, triangles, deltas (57, n, 3) float64, landmark vertex indices) of the face area."""
    n = ict.face_vertices
    return ict.neutral[:n], ict.face_triangles(), ict.expression_deltas[:, :n].astype(np.float64), ict.landmarks68
