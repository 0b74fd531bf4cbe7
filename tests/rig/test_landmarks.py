import numpy as np

from lifelike.rig.landmarks import template_landmarks
from lifelike.types import Mesh


def test_auto_landmarks_land_near_icts_own_68(ict):
    mesh = Mesh(ict.neutral, ict.triangles)
    found = template_landmarks(mesh)
    err_mm = 10 * np.linalg.norm(found - ict.neutral[ict.landmarks68], axis=1)  # the model is in cm
    inner = err_mm[17:]  # the jaw contour follows the silhouette, ICT's the jaw bone: not comparable
    assert np.median(inner) < 5.0
    assert np.percentile(inner, 90) < 10.0
    assert np.median(err_mm[:17]) < 40.0
    # The points lie on the surface.
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(ict.neutral).query(found)
    assert dist.max() < 1.0
