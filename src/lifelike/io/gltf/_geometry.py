"""Surface frames of the GLB writer: per-vertex tangents from the UV layout, and the normal
deltas of a morph target (what a viewer needs to shade an expression with its own normals)."""

from __future__ import annotations

import numpy as np

from lifelike.vectors import unit_rows

__all__ = ["vertex_tangents", "NormalDeltas"]


def vertex_tangents(vertices: np.ndarray, normals: np.ndarray, uv: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per-vertex tangents with handedness, from the UV layout (MikkTSpace-like).

    Per triangle, the tangent ``dP/du`` and bitangent ``dP/dv`` of the texture mapping (``uv``
    with v *up*, as in :class:`~lifelike.types.Mesh`; the same frame as Blender's) are
    accumulated per vertex weighted by the triangle's UV area, made orthogonal to the normal
    (Gram-Schmidt) and given the handedness ``w = sign((n x t) . b)``. glTF's ``bitangent = cross(n, t) * w``
    then points toward +v, where a normal map's green channel points.

    Parameters
    ----------
    vertices, normals : (n, 3) float
        Positions and unit normals (in the space the tangents are wanted in).
    uv : (n, 2) float
    triangles : (m, 3) int

    Returns
    -------
    (n, 4) float64
        Unit ``xyz`` perpendicular to the normal and ``w`` = +1 or -1. Vertices without a usable
        UV gradient get an arbitrary unit vector perpendicular to their normal.
    """
    v, n, uv, t = (np.asarray(a) for a in (vertices, normals, uv, triangles))
    p0 = v[t[:, 0]]
    e1, e2 = v[t[:, 1]] - p0, v[t[:, 2]] - p0
    d1, d2 = uv[t[:, 1]] - uv[t[:, 0]], uv[t[:, 2]] - uv[t[:, 0]]
    # det * dP/du and det * dP/dv, times sign(det): |det| (twice the UV area) weights each triangle
    # as its area does for a uniform UV layout, and a triangle without UV extent adds nothing
    sign = np.sign(d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1])[:, None]
    tan = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * sign
    bit = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * sign
    acc_t = _corner_sum(t, tan, len(v))
    acc_b = _corner_sum(t, bit, len(v))
    ortho = acc_t - n * np.sum(acc_t * n, axis=1, keepdims=True)
    length = np.sqrt(np.einsum("ij,ij->i", ortho, ortho))
    bad = ~(length > 1e-9 * (length.max() if len(length) else 0.0))  # relative: any unit system
    if bad.any():  # any perpendicular: cross with the axis least aligned with the normal
        axis = np.eye(3)[np.argmin(np.abs(n[bad]), axis=1)]
        ortho[bad] = np.cross(n[bad], axis)
    ortho = unit_rows(ortho)
    w = np.where(np.sum(np.cross(n, ortho) * acc_b, axis=1) < 0, -1.0, 1.0)
    return np.column_stack([ortho, w])


def _corner_sum(triangles: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``(n, 3)``: each vertex's sum of ``values (m, 3)`` over the triangles it is a corner of."""
    flat = triangles.reshape(-1)
    return np.stack([np.bincount(flat, np.repeat(values[:, k], 3), minlength=n) for k in range(3)], axis=1)



class NormalDeltas:
    """Change of the area-weighted vertex normals when a delta moves some vertices.

    Only the triangles touching a moving vertex are recomputed, so a target that moves 7 % of a
    50k-vertex face costs a few milliseconds.
    """

    def __init__(self, positions: np.ndarray, triangles: np.ndarray):
        self.p, self.t = positions, triangles
        self.cross = np.cross(positions[triangles[:, 1]] - positions[triangles[:, 0]], positions[triangles[:, 2]] - positions[triangles[:, 0]])
        self.acc = _corner_sum(triangles, self.cross, len(positions))
        self.rest = unit_rows(self.acc)

    def __call__(self, delta: np.ndarray, tolerance: float) -> np.ndarray:
        moving = np.einsum("ij,ij->i", delta, delta) > tolerance**2
        touched = np.flatnonzero(moving[self.t].any(axis=1))
        out = np.zeros_like(self.p)
        if not len(touched):
            return out
        t = self.t[touched]
        q = self.p + delta
        change = np.cross(q[t[:, 1]] - q[t[:, 0]], q[t[:, 2]] - q[t[:, 0]]) - self.cross[touched]
        acc = _corner_sum(t, change, len(self.p))
        corners = np.unique(t)
        out[corners] = unit_rows(self.acc[corners] + acc[corners]) - self.rest[corners]
        return out

