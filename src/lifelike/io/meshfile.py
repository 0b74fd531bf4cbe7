"""Readers for the meshes and templates users give us: OBJ, PLY, GLB/glTF.

Every reader returns a :class:`~lifelike.types.Mesh` in the file's own coordinates (pass
``transform`` to map export-space files back to image space), keeps the file's vertex order, splits
polygons into triangle fans, and validates the result (:func:`validate_mesh`): an empty mesh,
NaN/infinite coordinates, indices out of range and degenerate triangles raise
:class:`~lifelike.errors.MeshInputError` with a message that names the file and the fix. No other
exception type escapes for a malformed file.
"""

from __future__ import annotations

import logging
import os
import warnings
from pathlib import Path

import numpy as np

from lifelike.errors import InputFileError, MeshInputError
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh
from lifelike.vectors import unit_rows

__all__ = ["read_mesh", "read_obj", "read_ply", "read_ply_attributes", "read_glb", "validate_mesh", "MESH_SUFFIXES"]

logger = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".usd", ".usda", ".usdc", ".usdz")


def read_mesh(path: os.PathLike | str, *, transform: ExportTransform | None = None, drop_degenerate: bool = False) -> Mesh:
    """Read a triangle mesh from OBJ, PLY, glTF/GLB or USD (chosen by the suffix).

    Parameters
    ----------
    path : path-like
    transform : ExportTransform, optional
        If given, the file is taken to be in that export space and its points are mapped back to
        image space (``transform.invert``); normals are rotated back.
    drop_degenerate : bool
        Drop degenerate triangles with a warning instead of raising.

    Returns
    -------
    Mesh

    Raises
    ------
    InputFileError
        Missing, unreadable or unsupported file.
    MeshInputError
        The file is malformed or the mesh invalid (see :func:`validate_mesh`).
    """
    path = _existing(path)
    suffix = path.suffix.lower()
    if suffix == ".obj":
        mesh = read_obj(path, drop_degenerate=drop_degenerate)
    elif suffix == ".ply":
        mesh = read_ply(path, drop_degenerate=drop_degenerate)
    elif suffix in (".glb", ".gltf"):
        mesh = read_glb(path, drop_degenerate=drop_degenerate).mesh
    elif suffix in (".usd", ".usda", ".usdc", ".usdz"):
        from lifelike.io.usd import read_usd

        mesh = read_usd(path, drop_degenerate=drop_degenerate).mesh
    else:
        raise InputFileError(f"{path}: unsupported mesh format {suffix!r}; give one of {', '.join(MESH_SUFFIXES)}")
    if transform is None:
        return mesh
    normals = None if mesh.normals is None else transform.apply_vectors(mesh.normals)
    return Mesh(transform.invert(mesh.vertices), mesh.triangles, normals, mesh.uv, mesh.pixel)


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


def _existing(path: os.PathLike | str) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file; check the path")
    if not path.is_file():
        raise InputFileError(f"{path}: is a folder, not a mesh file")
    return path


def _read_bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read ({exc.strerror}); check the permissions") from exc
    if not data:
        raise MeshInputError(f"{path}: the file is empty; give a mesh file")
    return data


def _parse(text: bytes, dtype, count: int, what: str, path: Path) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        flat = np.fromstring(text, dtype=dtype, sep=" ")
    if flat.size != count:
        raise MeshInputError(f"{path}: a {what} line holds something that is not a number or index; the file is malformed")
    return flat


class _ObjLines:
    """The lines of an OBJ file classified by keyword, without a Python loop over the lines."""

    KINDS = {b"v": 1, b"vt": 2, b"vn": 3, b"f": 4, b"g": 5, b"o": 5}

    def __init__(self, data: bytes):
        if not data.endswith(b"\n"):
            data += b"\n"
        self.buffer = np.frombuffer(data, np.uint8).copy()
        ends = np.flatnonzero(self.buffer == 10)
        self.starts = np.concatenate([[0], ends[:-1] + 1])
        self.lengths = ends + 1 - self.starts
        padded = np.concatenate([self.buffer, np.full(3, 10, np.uint8)])
        c0, c1, c2 = (padded[self.starts + i] for i in range(3))
        space = lambda c: (c == 32) | (c == 9)  # noqa: E731
        kind = np.zeros(len(self.starts), np.uint8)
        kind[(c0 == ord("v")) & space(c1)] = 1
        kind[(c0 == ord("v")) & (c1 == ord("t")) & space(c2)] = 2
        kind[(c0 == ord("v")) & (c1 == ord("n")) & space(c2)] = 3
        kind[(c0 == ord("f")) & space(c1)] = 4
        kind[((c0 == ord("g")) | (c0 == ord("o"))) & space(c1)] = 5
        self.kind = kind
        # blank the keywords so that what is left of a line is its numbers
        keyword = np.where(kind == 1, 1, np.where((kind == 2) | (kind == 3), 2, np.where(kind > 0, 1, 0)))
        for i in (0, 1):
            at = self.starts[keyword > i] + i
            self.buffer[at] = 32
        self._bytes_kind = None

    def count(self, kind: int) -> int:
        return int((self.kind == kind).sum())

    def text(self, kind: int, lines: np.ndarray | None = None) -> bytes:
        """The bytes of all lines of ``kind`` (or of the given line numbers), keyword blanked."""
        rows = np.flatnonzero(self.kind == kind) if lines is None else np.asarray(lines)
        if not len(rows):
            return b""
        breaks = np.flatnonzero(np.diff(rows) != 1)
        firsts, lasts = rows[np.concatenate([[0], breaks + 1])], rows[np.concatenate([breaks, [len(rows) - 1]])]
        if len(firsts) <= 64:  # the usual layout: each kind in a few contiguous blocks
            ends = self.starts[lasts] + self.lengths[lasts]
            return b"".join(self.buffer[a:b].tobytes() for a, b in zip(self.starts[firsts], ends))
        select = np.zeros(len(self.kind), bool)
        select[rows] = True
        return self.buffer[np.repeat(select, self.lengths)].tobytes()

    def names(self) -> tuple[np.ndarray, list[str]]:
        """For every line, the index of the group (``g``/``o`` line) it follows (-1 before any)."""
        heads = np.flatnonzero(self.kind == 5)
        names = [bytes(self.buffer[s : s + n]).strip().decode("utf-8", "replace") for s, n in zip(self.starts[heads], self.lengths[heads])]
        owner = np.searchsorted(heads, np.arange(len(self.kind)), side="right") - 1
        return owner, names


def read_obj(path: os.PathLike | str, *, group: str | None = None, drop_degenerate: bool = False) -> Mesh:
    """Read a Wavefront OBJ file.

    Parameters
    ----------
    path : path-like
    group : str, optional
        Keep only the faces of this ``g``/``o`` group (all vertices are kept, in file order).
    drop_degenerate : bool
        See :func:`validate_mesh`.

    Returns
    -------
    Mesh
        ``uv`` and ``normals`` are set when every vertex has one texture coordinate / normal
        (files whose seams give a vertex several are read without them). Polygons are split into
        fans; negative (relative) indices are resolved against all vertices of the file. Extra
        numbers on ``v`` lines (vertex colours) are ignored.
    """
    path = _existing(path)
    lines = _ObjLines(_read_bytes(path))
    vertices = _rows(lines, 1, 3, "v", path)
    face_lines = None
    if group is not None:
        owner, names = lines.names()
        wanted = [i for i, name in enumerate(names) if name == group]
        face_lines = np.flatnonzero((lines.kind == 4) & np.isin(owner, wanted))
        if not len(face_lines):
            raise MeshInputError(f"{path}: no faces in group {group!r} (groups: {', '.join(sorted(set(names)))[:200]}); check the name")
    n_faces = lines.count(4) if face_lines is None else len(face_lines)
    corners, lengths = _face_corners(lines.text(4, face_lines), n_faces, path)
    triangles = _fans(corners[:, 0], lengths, len(vertices))
    uv = normals = None
    if (corners[:, 1] != 0).all():
        uv = _per_vertex(corners[:, 0], corners[:, 1], _rows(lines, 2, 2, "vt", path), len(vertices), "texture coordinate", path)
    if (corners[:, 2] != 0).all():
        normals = _per_vertex(corners[:, 0], corners[:, 2], _rows(lines, 3, 3, "vn", path), len(vertices), "normal", path)
    return validate_mesh(Mesh(vertices, triangles, normals, uv), path, drop_degenerate=drop_degenerate)


def _rows(lines: _ObjLines, kind: int, width: int, what: str, path: Path) -> np.ndarray:
    """``(count, width)`` numbers of the lines of ``kind``; extra columns (colours, w) are dropped."""
    n = lines.count(kind)
    if n == 0:
        return np.zeros((0, width))
    text = lines.text(kind)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        flat = np.fromstring(text, dtype=np.float64, sep=" ")
    if flat.size == n * width:
        return flat.reshape(n, width)
    rows = [line.split() for line in text.splitlines()]
    if len(rows) != n or any(len(r) < width for r in rows):
        raise MeshInputError(f"{path}: a {what} line has fewer than {width} numbers; the file is malformed")
    try:
        return np.array([r[:width] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise MeshInputError(f"{path}: a {what} line holds something that is not a number; the file is malformed") from exc


def _face_corners(text: bytes, n_faces: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(corners (c, 3) int64 v/vt/vn with 0 = absent, corners per face (f,))`` of OBJ face lines."""
    if n_faces == 0:
        raise MeshInputError(f"{path}: the file has no faces (a point cloud?); give a file with faces")
    buffer = np.frombuffer(text, np.uint8)
    space = (buffer == 32) | (buffer == 9) | (buffer == 10) | (buffer == 13)
    starts = np.flatnonzero(~space & np.concatenate([[True], space[:-1]]))
    ends = np.flatnonzero(buffer == 10)
    lengths = np.bincount(np.searchsorted(ends, starts), minlength=n_faces)[:n_faces]
    tokens = len(starts)
    slashes = text.count(b"/")
    if slashes == 0:
        layout = [0]
    elif slashes == tokens and b"//" not in text:
        layout = [0, 1]
    elif slashes == 2 * tokens and text.count(b"//") == tokens:
        layout, text = [0, 2], text.replace(b"//", b"/")
    elif slashes == 2 * tokens and b"//" not in text:
        layout = [0, 1, 2]
    else:
        # mixed layouts in one file: spell every corner out as v/vt/vn with 0 for a missing one
        spelled = []
        for token in text.split():
            parts = (token.split(b"/") + [b"", b""])[:3]
            spelled.append(b"/".join(p or b"0" for p in parts))
        layout, text = [0, 1, 2], b" ".join(spelled)
    flat = _parse(text.replace(b"/", b" "), np.int64, tokens * len(layout), "face", path)
    corners = np.zeros((tokens, 3), np.int64)
    corners[:, layout] = flat.reshape(tokens, len(layout))
    if (lengths < 3).any():
        raise MeshInputError(f"{path}: face {int(np.argmax(lengths < 3))} has fewer than 3 corners; the file is malformed")
    return corners, lengths


def _fans(index: np.ndarray, lengths: np.ndarray, n_vertices: int) -> np.ndarray:
    """Triangle fans ``(t, 3)`` of polygons given by 1-based (or negative) OBJ indices."""
    index = np.where(index < 0, index + n_vertices, index - 1)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    per = lengths - 2
    polygon = np.repeat(np.arange(len(lengths)), per)
    j = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per) + 1
    first = offsets[polygon]
    return np.column_stack([index[first], index[first + j], index[first + j + 1]])


def _per_vertex(v_index, a_index, values, n, what, path) -> np.ndarray | None:
    """Per-vertex attribute from per-corner indices, or None when a vertex has several values."""
    v = np.where(v_index < 0, v_index + n, v_index - 1)
    a = np.where(a_index < 0, a_index + len(values), a_index - 1)
    if (a < 0).any() or (a >= len(values)).any() or (v < 0).any() or (v >= n).any():
        raise MeshInputError(f"{path}: a face refers to a {what} that does not exist; the file is corrupt")
    chosen = np.full(n, -1, np.int64)
    chosen[v] = a
    if (chosen[v] != a).any():
        logger.debug("%s: vertices with several %ss (seams); reading without them", path, what)
        return None
    out = np.zeros((n, values.shape[1]))
    used = chosen >= 0
    out[used] = values[chosen[used]]
    return out


# ----------------------------------------------------------------------------------------- PLY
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
    path = _existing(path)
    mesh, _ = _read_ply(path)
    return validate_mesh(mesh, path, drop_degenerate=drop_degenerate)


def read_ply_attributes(path: os.PathLike | str) -> dict[str, np.ndarray]:
    """All properties of the PLY ``vertex`` element, by name, each ``(n,)`` in the file's dtype."""
    return _read_ply(_existing(path))[1]


def _read_ply(path: Path) -> tuple[Mesh, dict[str, np.ndarray]]:
    data = _read_bytes(path)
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
    return _fans(flat + 1, lengths, 0)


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


# ------------------------------------------------------------------------------------- glTF / GLB
# The reader works on the parsed JSON itself (plain dicts): decoding it into pygltflib's dataclasses
# costs a second for a 60-target rig, and a malformed file then fails in less predictable ways.
_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_UNSUPPORTED = ("KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression")
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def read_glb(path: os.PathLike | str, *, require_targets: bool = False, drop_degenerate: bool = False):
    """Read a binary (``.glb``) or JSON (``.gltf``) glTF 2.0 file: mesh, morph targets, strands.

    The triangle mesh is the mesh with the most morph targets (then the most vertices) among the
    scene's nodes; its ``TRIANGLES`` primitives are merged and its node's world transform applied.
    Strands come from the first ``LINES`` primitive (as :func:`lifelike.io.gltf.glb_bytes` writes
    them). Target names come from ``mesh.extras.targetNames`` (or the primitive's), else
    ``target_<i>``.

    Parameters
    ----------
    path : path-like
    require_targets : bool
        The file is an expression template: it must have morph targets.
    drop_degenerate : bool
        See :func:`validate_mesh`.

    Returns
    -------
    GltfScene

    Raises
    ------
    InputFileError
        Missing or unreadable file.
    MeshInputError
        Not glTF, truncated, inconsistent accessors, no triangle mesh, invalid geometry.
    TemplateError
        ``require_targets`` and the mesh has no morph targets.
    """
    from lifelike.errors import LifelikeError, TemplateError

    path = _existing(path)
    data = _read_bytes(path)
    try:
        gltf, blob = _load_gltf(path, data)
        scene = _gltf_scene(gltf, blob, path, drop_degenerate)
    except LifelikeError:
        raise
    except Exception as exc:  # a malformed file must not escape as another exception type
        raise MeshInputError(f"{path}: malformed glTF ({type(exc).__name__}: {exc}); re-export the file") from exc
    if require_targets and not scene.morph_targets:
        raise TemplateError(f"{path}: the mesh has no morph targets; an expression template needs one per expression (blendshape)")
    return scene


def _load_gltf(path: Path, data: bytes) -> tuple[dict, bytes | None]:
    import json
    import struct

    if data[:4] != b"glTF":
        if path.suffix.lower() == ".glb":
            raise MeshInputError(f"{path}: not a GLB file (no 'glTF' magic); give a glTF 2.0 binary")
        return _json_object(json.loads(data.decode("utf-8")), path), None
    if len(data) < 20:
        raise MeshInputError(f"{path}: truncated GLB (no chunk header); re-export the file")
    version, length = struct.unpack("<II", data[4:12])
    if version != 2:
        raise MeshInputError(f"{path}: GLB version {version} is not glTF 2.0; convert the file to glTF 2.0")
    if length > len(data):
        raise MeshInputError(f"{path}: truncated GLB ({len(data)} of {length} bytes); the download or copy is incomplete")
    json_length, json_type = struct.unpack("<I4s", data[12:20])
    if json_type != b"JSON" or 20 + json_length > length:
        raise MeshInputError(f"{path}: malformed GLB (first chunk is not JSON); re-export the file")
    gltf = _json_object(json.loads(data[20 : 20 + json_length].decode("utf-8")), path)
    blob, at = None, 20 + json_length
    if at + 8 <= length:
        bin_length, bin_type = struct.unpack("<I4s", data[at : at + 8])
        if bin_type == b"BIN\0":
            if at + 8 + bin_length > length:
                raise MeshInputError(f"{path}: truncated GLB binary chunk; the file is incomplete")
            blob = data[at + 8 : at + 8 + bin_length]
    return gltf, blob


def _json_object(value, path: Path) -> dict:
    if not isinstance(value, dict) or not str(value.get("asset", {}).get("version", "")).startswith("2"):
        raise MeshInputError(f"{path}: not a glTF 2.0 document (asset.version missing or not 2.x)")
    required = [e for e in value.get("extensionsRequired", []) if e in _UNSUPPORTED]
    if required:
        raise MeshInputError(f"{path}: uses {required[0]} compression, which lifelike does not decode; re-export without mesh compression")
    return value


def _buffers(gltf: dict, blob: bytes | None, path: Path) -> list[bytes]:
    import base64
    from urllib.parse import unquote

    out = []
    for i, buffer in enumerate(gltf.get("buffers", [])):
        uri = buffer.get("uri")
        if uri is None:
            if blob is None:
                raise MeshInputError(f"{path}: buffer {i} has no data (missing GLB binary chunk)")
            data = blob
        elif uri.startswith("data:"):
            data = base64.b64decode(uri.split(",", 1)[1])
        else:
            file = path.parent / unquote(uri)
            if not file.is_file():
                raise MeshInputError(f"{path}: buffer file {uri!r} is missing; keep it beside the .gltf")
            data = file.read_bytes()
        if len(data) < int(buffer.get("byteLength", 0)):
            raise MeshInputError(f"{path}: buffer {i} is truncated ({len(data)} of {buffer['byteLength']} bytes)")
        out.append(data)
    return out


class _Accessors:
    """Reads accessors (strided views, sparse substitution, normalised integers) as arrays."""

    def __init__(self, gltf: dict, buffers: list[bytes], path: Path):
        self.gltf, self.buffers, self.path = gltf, buffers, path

    def __call__(self, index: int) -> np.ndarray:
        acc = self.gltf["accessors"][index]
        k, dtype = _WIDTHS[acc["type"]], np.dtype(_COMPONENTS[acc["componentType"]])
        count = int(acc["count"])
        out = np.zeros((count, k), dtype)
        if acc.get("bufferView") is not None:
            out = self._view(acc["bufferView"], acc.get("byteOffset", 0), count, k, dtype)
        sparse = acc.get("sparse")
        if sparse and sparse.get("count"):
            n = int(sparse["count"])
            ind, val = sparse["indices"], sparse["values"]
            idx = self._view(ind["bufferView"], ind.get("byteOffset", 0), n, 1, np.dtype(_COMPONENTS[ind["componentType"]]))[:, 0]
            values = self._view(val["bufferView"], val.get("byteOffset", 0), n, k, dtype)
            if idx.size and int(idx.max()) >= count:
                raise MeshInputError(f"{self.path}: sparse accessor {index} refers past its {count} elements")
            out[idx.astype(np.int64)] = values
        if acc.get("normalized") and dtype.kind in "iu":
            out = np.maximum(out / float(np.iinfo(dtype).max), -1.0)
        return out

    def _view(self, view_index: int, offset: int, count: int, k: int, dtype: np.dtype) -> np.ndarray:
        view = self.gltf["bufferViews"][view_index]
        data = self.buffers[view.get("buffer", 0)]
        item = dtype.itemsize * k
        stride = view.get("byteStride") or item
        base = view.get("byteOffset", 0)
        start = base + offset
        end = start + (stride * (count - 1) + item if count else 0)
        if end > base + view["byteLength"] or end > len(data) or start < 0:
            raise MeshInputError(f"{self.path}: an accessor reads past the end of buffer view {view_index}; the file is truncated")
        if count == 0:
            return np.zeros((0, k), dtype)
        return np.ndarray((count, k), dtype=dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize)).copy()


def _world_nodes(gltf: dict) -> list[tuple[int, np.ndarray]]:
    """``(node index, 4x4 world matrix)`` of every node of the default scene, depth first."""
    nodes = gltf.get("nodes", [])
    scenes = gltf.get("scenes")
    roots = scenes[gltf.get("scene", 0)].get("nodes", []) if scenes else range(len(nodes))
    out, stack, seen = [], [(int(r), np.eye(4)) for r in reversed(list(roots))], set()
    while stack:
        index, parent = stack.pop()
        if index in seen:
            raise MeshInputError("the node hierarchy has a cycle")
        seen.add(index)
        world = parent @ _local_matrix(nodes[index])
        out.append((index, world))
        stack += [(int(c), world) for c in reversed(nodes[index].get("children", []))]
    return out


def _local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # glTF stores column-major
    m = np.eye(4)
    if "rotation" in node:
        x, y, z, w = node["rotation"]
        m[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    if "scale" in node:
        m[:3, :3] = m[:3, :3] * np.asarray(node["scale"], np.float64)[None, :]
    if "translation" in node:
        m[:3, 3] = node["translation"]
    return m


def _target_names(mesh: dict, count: int) -> list[str]:
    primitive = (mesh.get("primitives") or [{}])[0]
    names = (mesh.get("extras") or {}).get("targetNames") or (primitive.get("extras") or {}).get("targetNames") or []
    names = [str(n) for n in names][:count]
    names += [f"target_{i}" for i in range(len(names), count)]
    seen: dict[str, int] = {}
    unique = []
    for n in names:  # duplicate names would silently replace each other in the dict
        seen[n] = seen.get(n, 0) + 1
        unique.append(n if seen[n] == 1 else f"{n}.{seen[n] - 1}")
    return unique


def _gltf_scene(gltf: dict, blob, path: Path, drop_degenerate: bool):
    from lifelike.io.gltf import GltfScene

    read = _Accessors(gltf, _buffers(gltf, blob, path), path)
    meshes = gltf.get("meshes", [])
    placed = [(i, w) for i, w in _world_nodes(gltf) if gltf["nodes"][i].get("mesh") is not None]
    mode = lambda p: p.get("mode", 4)  # noqa: E731
    tri_nodes = [(i, w) for i, w in placed if any(mode(p) == 4 for p in meshes[gltf["nodes"][i]["mesh"]]["primitives"])]
    line_nodes = [(i, w) for i, w in placed if any(mode(p) == 1 for p in meshes[gltf["nodes"][i]["mesh"]]["primitives"])]
    if not tri_nodes:
        raise MeshInputError(f"{path}: no triangle mesh in the file; give a glTF with a mesh")

    def score(item):
        prims = meshes[gltf["nodes"][item[0]]["mesh"]]["primitives"]
        return (max(len(p.get("targets", [])) for p in prims), sum(gltf["accessors"][p["attributes"]["POSITION"]]["count"] for p in prims))

    node_index, world = max(tri_nodes, key=score)
    mesh_def = meshes[gltf["nodes"][node_index]["mesh"]]
    mesh, targets = _merged_primitives(mesh_def, [p for p in mesh_def["primitives"] if mode(p) == 4], read, world, path)
    mesh = validate_mesh(mesh, path, drop_degenerate=drop_degenerate)  # vertices (and targets) unchanged
    strands, strand_targets = _strands(gltf, line_nodes[0], read) if line_nodes else (None, {})
    animation = _animation(gltf, node_index, list(targets), read)
    images = tuple(_image_bytes(gltf, im, read.buffers) for im in gltf.get("images", []))
    scenes = gltf.get("scenes") or [{}]
    extras = dict(scenes[gltf.get("scene", 0)].get("extras") or {})
    return GltfScene(mesh, targets, strands, strand_targets, animation, extras, images)


def _merged_primitives(mesh_def: dict, prims: list[dict], read, world, path):
    linear = world[:3, :3]
    normal_matrix = np.linalg.inv(linear).T if abs(np.linalg.det(linear)) > 1e-300 else linear
    moved = lambda a: a if np.array_equal(linear, np.eye(3)) else a @ linear.T  # noqa: E731
    counts = {len(p.get("targets", [])) for p in prims}
    if len(counts) > 1:
        raise MeshInputError(f"{path}: the primitives of mesh {mesh_def.get('name')!r} have different numbers of morph targets")
    names = _target_names(mesh_def, counts.pop())
    vertices, triangles, normals, uvs, deltas, offset = [], [], [], [], [[] for _ in names], 0
    for p in prims:
        attributes = p["attributes"]
        v = read(attributes["POSITION"]).astype(np.float64)
        t = read(p["indices"]).astype(np.int64).reshape(-1) if "indices" in p else np.arange(len(v))
        if len(t) % 3:
            raise MeshInputError(f"{path}: a triangle primitive has {len(t)} indices, not a multiple of 3")
        vertices.append(moved(v) + world[:3, 3])
        triangles.append(t.reshape(-1, 3) + offset)
        normals.append(unit_rows(read(attributes["NORMAL"]) @ normal_matrix.T) if "NORMAL" in attributes else None)
        uvs.append(read(attributes["TEXCOORD_0"]) * [1.0, -1.0] + [0.0, 1.0] if "TEXCOORD_0" in attributes else None)
        for k, target in enumerate(p.get("targets", [])):
            deltas[k].append(moved(read(target["POSITION"]).astype(np.float64)) if "POSITION" in target else np.zeros_like(v))
        offset += len(v)
    join = lambda parts: None if any(x is None for x in parts) else parts[0] if len(parts) == 1 else np.concatenate(parts)  # noqa: E731
    mesh = Mesh(np.concatenate(vertices), np.concatenate(triangles), join(normals), join(uvs))
    return mesh, {name: join(d) for name, d in zip(names, deltas)}


def _strands(gltf: dict, placed, read):
    """Strands from a LINES primitive: a strand is a chain of segments, each starting where the last ended."""
    from lifelike.types import Strands

    node_index, world = placed
    mesh_def = gltf["meshes"][gltf["nodes"][node_index]["mesh"]]
    prim = next(p for p in mesh_def["primitives"] if p.get("mode", 4) == 1)
    attributes = prim["attributes"]
    linear = world[:3, :3]
    points = read(attributes["POSITION"]).astype(np.float64) @ linear.T + world[:3, 3]
    flat = read(prim["indices"])[:, 0] if "indices" in prim else np.arange(len(points))
    lines = flat.astype(np.int64).reshape(-1, 2)
    scale = float(np.cbrt(abs(np.linalg.det(linear)))) or 1.0
    width = read(attributes["_WIDTH"])[:, 0] * scale if "_WIDTH" in attributes else np.zeros(len(points))
    region = read(attributes["_REGION"])[:, 0] if "_REGION" in attributes else np.zeros(len(points))
    breaks = np.concatenate([[True], lines[1:, 0] != lines[:-1, 1]])
    counts = np.bincount(np.cumsum(breaks) - 1) + 1
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    index = np.empty(int(counts.sum()), np.int64)
    index[starts] = lines[breaks, 0]
    rest = np.ones(len(index), bool)
    rest[starts] = False
    index[rest] = lines[:, 1]
    targets = {}
    for name, target in zip(_target_names(mesh_def, len(prim.get("targets", []))), prim.get("targets", [])):
        delta = read(target["POSITION"]).astype(np.float64) @ linear.T if "POSITION" in target else np.zeros_like(points)
        targets[name] = delta[index]
    roots = index[starts]
    strands = Strands(points[index], counts.astype(np.int64), width[index].astype(np.float64), np.rint(region[roots]).astype(np.int64))
    return strands, targets


def _animation(gltf: dict, node_index: int, names: list[str], read):
    from lifelike.io.gltf import MorphAnimation

    for anim in gltf.get("animations", []):
        for channel in anim.get("channels", []):
            target = channel.get("target", {})
            if target.get("node") == node_index and target.get("path") == "weights" and names:
                sampler = anim["samplers"][channel["sampler"]]
                times = read(sampler["input"])[:, 0].astype(np.float64)
                weights = read(sampler["output"]).astype(np.float64).reshape(len(times), -1)
                if weights.shape[1] != len(names):  # CUBICSPLINE keeps in/out tangents beside each value
                    weights = weights.reshape(len(times), 3, len(names))[:, 1]
                return MorphAnimation(times, weights, tuple(names), anim.get("name") or "animation")
    return None


def _image_bytes(gltf: dict, image: dict, buffers: list[bytes]) -> bytes:
    if image.get("bufferView") is None:
        return b""
    view = gltf["bufferViews"][image["bufferView"]]
    start = view.get("byteOffset", 0)
    return bytes(buffers[view.get("buffer", 0)][start : start + view["byteLength"]])
