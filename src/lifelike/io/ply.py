"""Binary little-endian PLY writer with per-vertex extra attributes.

PLY is the format that carries what OBJ and glTF cannot name: any per-vertex scalar or vector
(wrinkle displacement, wrinkle id, hair mask ...) as extra ``vertex`` properties, readable by
MeshLab, CloudCompare, Blender (named attributes) and :func:`lifelike.io.meshfile.read_ply`.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from lifelike.io.atomic import atomic_path
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh

__all__ = ["write_ply", "PLY_TYPES"]

logger = logging.getLogger(__name__)

#: PLY type name of each numpy dtype the writer emits (little-endian).
PLY_TYPES = {
    np.dtype("<f4"): "float",
    np.dtype("<f8"): "double",
    np.dtype("<i4"): "int",
    np.dtype("<u4"): "uint",
    np.dtype("<i2"): "short",
    np.dtype("<u2"): "ushort",
    np.dtype("i1"): "char",
    np.dtype("u1"): "uchar",
}
_RESERVED = {"x", "y", "z", "nx", "ny", "nz", "s", "t"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def write_ply(
    path: os.PathLike | str,
    mesh: Mesh,
    *,
    transform: ExportTransform | None = None,
    vertex_attributes: Mapping[str, np.ndarray] | None = None,
    double: bool = False,
) -> Path:
    """Write ``mesh`` as binary little-endian PLY.

    Parameters
    ----------
    path : path-like
        The ``.ply`` file (written atomically).
    mesh : Mesh
        Positions, and ``normals`` (``nx ny nz``) and ``uv`` (``s t``, v up) when present.
    transform : ExportTransform, optional
        Image space -> metres; None writes the coordinates as they are.
    vertex_attributes : dict of str -> (n,) or (n, k) array, optional
        Extra per-vertex properties, in the given order. A ``(n, k)`` array becomes ``name_0`` ..
        ``name_{k-1}``. Floats are written as ``float`` (``double`` if ``double``), integers as
        ``int`` (``uint`` for unsigned), booleans as ``uchar``. These are data, not geometry: the
        transform does not touch them.
    double : bool
        Write positions, normals, uv and float attributes as 64-bit ``double``.

    Returns
    -------
    Path
    """
    path = Path(path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    n = len(vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"mesh must have (n, 3) vertices and (m, 3) triangles, got {vertices.shape}, {triangles.shape}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= n):
        raise ValueError("mesh.triangles index vertices that do not exist")
    real = np.dtype("<f8") if double else np.dtype("<f4")
    normals = None if mesh.normals is None else np.asarray(mesh.normals, dtype=np.float64)
    if transform is not None:
        vertices = transform.apply(vertices)
        normals = None if normals is None else transform.apply_vectors(normals)

    columns: list[tuple[str, np.ndarray]] = [(c, vertices[:, i]) for i, c in enumerate("xyz")]
    if normals is not None:
        columns += [(c, normals[:, i]) for i, c in enumerate(("nx", "ny", "nz"))]
    if mesh.uv is not None:
        uv = np.asarray(mesh.uv, dtype=np.float64)
        columns += [("s", uv[:, 0]), ("t", uv[:, 1])]
    columns = [(name, values.astype(real)) for name, values in columns]
    for name, values in (vertex_attributes or {}).items():
        columns += _attribute_columns(name, np.asarray(values), n, real)

    record = np.dtype([(name, values.dtype) for name, values in columns])
    table = np.empty(n, dtype=record)
    for name, values in columns:
        table[name] = values
    faces = np.empty(len(triangles), dtype=[("count", "u1"), ("index", "<i4", (3,))])
    faces["count"] = 3
    faces["index"] = triangles

    header = ["ply", "format binary_little_endian 1.0", "comment lifelike", f"element vertex {n}"]
    header += [f"property {PLY_TYPES[values.dtype]} {name}" for name, values in columns]
    header += [f"element face {len(triangles)}", "property list uchar int vertex_indices", "end_header", ""]
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write("\n".join(header).encode("ascii"))
        fh.write(table.tobytes())
        fh.write(faces.tobytes())
    logger.info("wrote %s: %d vertices, %d triangles, %d properties", path, n, len(triangles), len(columns))
    return path


def _attribute_columns(name: str, values: np.ndarray, n: int, real: np.dtype) -> list[tuple[str, np.ndarray]]:
    if not _NAME.match(name) or name in _RESERVED:
        raise ValueError(f"vertex attribute name {name!r} must be an identifier other than {sorted(_RESERVED)}")
    if values.ndim not in (1, 2) or values.shape[0] != n:
        raise ValueError(f"vertex attribute {name!r} must be ({n},) or ({n}, k), got {values.shape}")
    if values.dtype == bool:
        values = values.astype("u1")
    elif np.issubdtype(values.dtype, np.floating):
        values = values.astype(real)
    elif np.issubdtype(values.dtype, np.unsignedinteger):
        values = values.astype("<u4")
    elif np.issubdtype(values.dtype, np.integer):
        values = values.astype("<i4")
    else:
        raise ValueError(f"vertex attribute {name!r} has unsupported dtype {values.dtype}")
    if values.ndim == 1:
        return [(name, values)]
    return [(f"{name}_{i}", values[:, i]) for i in range(values.shape[1])]
