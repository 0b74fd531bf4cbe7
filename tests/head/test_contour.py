"""Landmark marching: the jaw contour's points on the head's occluding contour."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lifelike.head.contour import contour_lines, contour_normals
from lifelike.render.raster import vertex_normals

_YUP_TO_IMAGE = np.diag([1.0, -1.0, -1.0])


def _turned(template, yaw: float) -> np.ndarray:
    """Template vertices in image space (pixels, y down, z away), turned by ``yaw`` degrees."""
    r = _YUP_TO_IMAGE @ Rotation.from_euler("y", yaw, degrees=True).as_matrix()
    return 1500.0 * template.mesh.vertices @ r.T


def test_marched_points_lie_on_the_occluding_contour_of_a_turned_head(template):
    lines = contour_lines(template)
    for yaw in (-35.0, 35.0):
        vertices = _turned(template, yaw)
        normals = vertex_normals(vertices, template.skin_triangles)
        fixed = template.landmarks @ (_YUP_TO_IMAGE @ Rotation.from_euler("y", yaw, degrees=True).as_matrix()).T * 1500.0
        outline = fixed[:, :2].copy()
        for _ in range(3):  # the outline's normals are the outline's own
            rows = lines.march(vertices, contour_normals(outline))
            outline[:17] = rows @ vertices[:, :2]
        facing = rows @ normals
        facing /= np.linalg.norm(facing, axis=1, keepdims=True)
        # the far cheek and jaw (turned away): the view grazes the surface at the marched points,
        # while their fixed vertices face away from it
        far = list(range(0, 7)) if yaw < 0 else list(range(10, 17))
        assert np.abs(facing[far, 2]).max() < 0.4, (yaw, np.round(facing[:, 2], 2))
        fixed_facing = normals[template.mesh.triangles[template.landmark_triangle[far], 0], 2]
        assert fixed_facing.mean() > facing[far, 2].mean() + 0.1, (yaw, fixed_facing)
        # nowhere is a marched point inside the fixed one's outline
        outward = np.einsum("ld,ld->l", outline[:17] - fixed[:17, :2], contour_normals(outline))
        assert outward.min() > -1.0, (yaw, np.round(outward, 1))


def test_a_frontal_heads_outline_is_near_its_jaw_landmarks(template):
    vertices = _turned(template, 0.0)
    fixed = template.landmarks @ _YUP_TO_IMAGE.T * 1500.0
    rows = contour_lines(template).march(vertices, contour_normals(fixed))
    size = np.linalg.norm(np.ptp(fixed[:, :2], axis=0))
    gap = np.linalg.norm(rows @ vertices[:, :2] - fixed[:17, :2], axis=1)
    assert np.median(gap) < 0.03 * size, gap / size
