"""Checks shared by every mesh reader and writer of :mod:`lifelike.io` (not a public API).

Readers use :func:`existing_file` and :func:`read_bytes` for the file itself, :func:`polygon_fans`
to split polygons, and :func:`validate_mesh` on the result: an empty mesh, NaN/infinite
coordinates, indices out of range and degenerate triangles raise
:class:`~lifelike.errors.MeshInputError` with a message that names the file and the fix. Writers
check the strands they are given with :func:`check_strands`.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from lifelike.errors import InputFileError, MeshInputError
from lifelike.types import Mesh, Strands

__all__ = ["validate_mesh", "existing_file", "read_bytes", "polygon_fans", "check_strands"]

logger = logging.getLogger(__name__)


def validate_mesh(mesh: Mesh, source: os.PathLike | str = "mesh", *, drop_degenerate: bool = False) -> Mesh:
    """Check a mesh read from a file; return it (without degenerate triangles if asked).

    Raises
    ------
    MeshInputError
        No vertices or no triangles; NaN or infinite vertices; triangle indices out of range;
        degenerate triangles (a repeated vertex or zero area) unless ``drop_degenerate``.
    """
    v = np.asarray(mesh.vertices)
    t = np.asarray(mesh.triangles)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise MeshInputError(f"{source}: the mesh has no vertices; give a file with a triangle mesh")
    if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0:
        raise MeshInputError(f"{source}: the mesh has no triangles (a point cloud?); give a file with faces")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise MeshInputError(
            f"{source}: {int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {int(np.argmax(bad))}); "
            "repair or re-export the mesh"
        )
    out = (t < 0) | (t >= len(v))
    if out.any():
        face = int(np.argmax(out.any(axis=1)))
        raise MeshInputError(
            f"{source}: triangle {face} refers to vertex {int(t[face][out[face]][0])} but the mesh has {len(v)} "
            "vertices; the file is corrupt or truncated"
        )
    degenerate = _degenerate(v, t)
    if degenerate.any():
        message = f"{source}: {int(degenerate.sum())} degenerate triangles (repeated vertex or zero area; first: triangle {int(np.argmax(degenerate))})"
        if not drop_degenerate:
            raise MeshInputError(message + "; clean the mesh (e.g. merge by distance, remove degenerate faces)")
        logger.warning("%s; dropped", message)
        keep = ~degenerate
        if not keep.any():
            raise MeshInputError(f"{source}: every triangle is degenerate; give a file with a real surface")
        return Mesh(v, t[keep], mesh.normals, mesh.uv, mesh.pixel)
    return mesh


def _degenerate(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    repeated = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2])
    p0 = v[t[:, 0]].astype(np.float64)
    area2 = np.linalg.norm(np.cross(v[t[:, 1]] - p0, v[t[:, 2]] - p0), axis=1)
    extent = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0
    return repeated | (area2 <= 1e-14 * extent * extent)


def existing_file(path: os.PathLike | str) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file; check the path")
    if not path.is_file():
        raise InputFileError(f"{path}: is a folder, not a mesh file")
    return path


def read_bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read ({exc.strerror}); check the permissions") from exc
    if not data:
        raise MeshInputError(f"{path}: the file is empty; give a mesh file")
    return data



def polygon_fans(index: np.ndarray, lengths: np.ndarray, n_vertices: int) -> np.ndarray:
    """Triangle fans ``(t, 3)`` of polygons given by 1-based (or negative) OBJ indices."""
    index = np.where(index < 0, index + n_vertices, index - 1)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    per = lengths - 2
    polygon = np.repeat(np.arange(len(lengths)), per)
    j = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per) + 1
    first = offsets[polygon]
    return np.column_stack([index[first], index[first + j], index[first + j + 1]])



def check_strands(strands: Strands) -> None:
    """Raise ``ValueError`` unless ``strands`` holds its arrays in USD's layout."""
    if (np.asarray(strands.counts).sum() != len(strands.points) or len(strands.widths) != len(strands.points)
            or len(strands.region) != len(strands.counts)):
        raise ValueError("strands: counts must sum to the points, widths be per point and region per strand")
