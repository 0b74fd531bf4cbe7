"""PLY: the binary little-endian writer with per-vertex extra attributes, and the reader.

PLY is the format that carries what OBJ and glTF cannot name: any per-vertex scalar or vector
(wrinkle displacement, wrinkle id, hair mask ...) as extra ``vertex`` properties, readable by
MeshLab, CloudCompare, Blender (named attributes) and :func:`read_ply` (ascii or binary, either endianness).
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from lifelike.errors import MeshInputError
from lifelike.io._validate import existing_file, polygon_fans, read_bytes, validate_mesh
from lifelike.io.atomic import atomic_path
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh

__all__ = ["write_ply", "read_ply", "read_ply_attributes", "PLY_TYPES"]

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


# ------------------------------------------------------------------------------------ reader
_PLY_DTYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def read_ply(path: os.PathLike | str, *, drop_degenerate: bool = False) -> Mesh:
    """Read a PLY file (ascii or binary, either endianness) as a triangle mesh.

    Uses ``x y z``, ``nx ny nz`` and ``s t`` / ``u v`` / ``texture_u texture_v`` of the ``vertex``
    element and the ``vertex_indices`` (or ``vertex_index``) list of ``face``; polygons are fanned.
    """
    path = existing_file(path)
    mesh, _ = _read_ply(path)
    return validate_mesh(mesh, path, drop_degenerate=drop_degenerate)


def read_ply_attributes(path: os.PathLike | str) -> dict[str, np.ndarray]:
    """All properties of the PLY ``vertex`` element, by name, each ``(n,)`` in the file's dtype."""
    return _read_ply(existing_file(path))[1]


def _read_ply(path: Path) -> tuple[Mesh, dict[str, np.ndarray]]:
    data = read_bytes(path)
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshInputError(f"{path}: not a PLY file (no 'ply' magic or 'end_header'); give a valid PLY")
    newline = data.find(b"\n", end)
    if newline < 0:
        raise MeshInputError(f"{path}: the PLY header never ends (no line break after 'end_header'); the file is truncated")
    body_start = newline + 1
    header = data[:end].decode("ascii", "replace").splitlines()
    fmt, elements = None, []
    try:
        for line in header:
            words = line.split()
            if not words:
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property":
                if words[1] == "list":
                    elements[-1][2].append((words[4], _PLY_DTYPES[words[2]], _PLY_DTYPES[words[3]]))
                else:
                    elements[-1][2].append((words[2], _PLY_DTYPES[words[1]], None))
    except (IndexError, KeyError, ValueError) as exc:
        raise MeshInputError(f"{path}: malformed PLY header ({exc}); re-export the file") from exc
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshInputError(f"{path}: unsupported PLY format {fmt!r}")
    for name, count, _ in elements:
        # Every element takes at least one byte, so a count beyond the file's size is a lie (and one
        # beyond 2**63 would overflow numpy's reader): refuse it before reading anything.
        if not 0 <= count <= len(data):
            raise MeshInputError(f"{path}: the PLY header declares {count} {name} elements in a "
                                 f"{len(data)}-byte file; the file is malformed, re-export it")
    reader = _PlyAscii(data[body_start:]) if fmt == "ascii" else _PlyBinary(data, body_start, "<" if "little" in fmt else ">")
    tables: dict[str, dict[str, np.ndarray]] = {}
    try:
        for name, count, props in elements:
            tables[name] = reader.element(count, props)
    except (ValueError, IndexError, TypeError, StopIteration, OverflowError) as exc:
        raise MeshInputError(f"{path}: the PLY data is truncated or malformed ({exc}); re-export the file") from exc
    vertex = tables.get("vertex", {})
    if not all(c in vertex for c in "xyz"):
        raise MeshInputError(f"{path}: the PLY has no vertex x/y/z; give a mesh file")
    vertices = np.column_stack([vertex[c] for c in "xyz"]).astype(np.float64)
    normals = np.column_stack([vertex[c] for c in ("nx", "ny", "nz")]).astype(np.float64) if "nx" in vertex else None
    uv = None
    for a, b in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
        if a in vertex and b in vertex:
            uv = np.column_stack([vertex[a], vertex[b]]).astype(np.float64)
            break
    face = tables.get("face", {})
    lists = face.get("vertex_indices", face.get("vertex_index"))
    triangles = np.zeros((0, 3), np.int64) if lists is None else _ply_fans(lists)
    return Mesh(vertices, triangles, normals, uv), vertex


def _ply_fans(lists: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    lengths, flat = lists
    if (lengths < 3).any():
        raise MeshInputError("a PLY face has fewer than 3 corners; the file is malformed")
    return polygon_fans(flat + 1, lengths, 0)


class _PlyBinary:
    def __init__(self, data: bytes, offset: int, endian: str):
        self.data, self.offset, self.endian = data, offset, endian

    def element(self, count: int, props) -> dict[str, np.ndarray]:
        if all(p[2] is None for p in props):
            dtype = np.dtype([(name, self.endian + t) for name, t, _ in props])
            table = np.frombuffer(self.data, dtype, count=count, offset=self.offset)
            self.offset += dtype.itemsize * count
            return {name: table[name] for name, _, _ in props}
        if len(props) == 1 and count:
            return self._single_list(count, *props[0])
        raise ValueError("elements mixing lists and scalars are not supported")

    def _single_list(self, count, name, count_type, item_type) -> dict[str, np.ndarray]:
        ct, it = np.dtype(self.endian + count_type), np.dtype(self.endian + item_type)
        first = int(np.frombuffer(self.data, ct, count=1, offset=self.offset)[0])
        uniform = np.dtype([("n", ct), ("i", it, (first,))])
        table = np.frombuffer(self.data, uniform, count=count, offset=self.offset) if first > 0 else None
        if table is not None and (table["n"] == first).all():  # fast path: all triangles (or all quads)
            self.offset += uniform.itemsize * count
            return {name: (table["n"].astype(np.int64), table["i"].reshape(-1).astype(np.int64))}
        lengths, items = [], []
        for _ in range(count):
            n = int(np.frombuffer(self.data, ct, count=1, offset=self.offset)[0])
            self.offset += ct.itemsize
            items.append(np.frombuffer(self.data, it, count=n, offset=self.offset))
            self.offset += it.itemsize * n
            lengths.append(n)
        return {name: (np.array(lengths, np.int64), np.concatenate(items).astype(np.int64))}


class _PlyAscii:
    def __init__(self, body: bytes):
        self.lines = iter(body.splitlines())

    def element(self, count: int, props) -> dict[str, np.ndarray]:
        rows = [next(self.lines).split() for _ in range(count)]
        if all(p[2] is None for p in props):
            table = np.array(rows, dtype=np.float64).reshape(count, len(props))
            return {name: table[:, i].astype(t) for i, (name, t, _) in enumerate(props)}
        if len(props) == 1:
            lengths = np.array([int(r[0]) for r in rows], np.int64)
            flat = np.array([int(x) for r in rows for x in r[1 : 1 + int(r[0])]], np.int64)
            return {props[0][0]: (lengths, flat)}
        raise ValueError("elements mixing lists and scalars are not supported")

