"""Wavefront OBJ: the writer (OBJ + MTL, with the photo as the texture) and the reader.

The vertex order is never changed: vertex ``i`` of the :class:`~lifelike.types.Mesh` is ``v``
line ``i`` of the file, and so are its ``vt`` and ``vn`` lines (faces use ``a/a/a``). Text is
formatted by vectorised digit arithmetic instead of Python's ``%`` per number: a 1M-vertex,
2M-triangle mesh is written in about a second instead of a minute (``benchmarks/export.py``);
the reader classifies lines with array operations too (:class:`_ObjLines`).
"""

from __future__ import annotations

import logging
import os
import shutil
import warnings
from pathlib import Path

import numpy as np

from lifelike.errors import MeshInputError
from lifelike.io._validate import existing_file, polygon_fans, read_bytes, validate_mesh
from lifelike.io.atomic import atomic_path, atomic_write_text, output_error
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh, Strands

__all__ = ["write_obj", "read_obj", "texture_pixels"]

logger = logging.getLogger(__name__)

_CHUNK = 1 << 17  # rows formatted at a time: bounds the memory of the text buffers
_SIGNIFICANT = 8  # digits kept for positions (rounded up to groups of 4): finer than float32


def _group_table() -> np.ndarray:
    """ASCII of 0000..9999 as ``uint32``: zero-padded, then leading (0 is blank), then units group."""
    padded = [b"%04d" % i for i in range(10000)]
    units = [(b"%4d" % i).replace(b" ", b"\0") for i in range(10000)]
    leading = [b"\0\0\0\0"] + units[1:]
    return np.frombuffer(b"".join(padded + leading + units), dtype=np.uint32)


_GROUPS = _group_table()


def write_obj(
    path: os.PathLike | str,
    mesh: Mesh,
    *,
    texture_path: os.PathLike | str | None = None,
    texture_image: np.ndarray | None = None,
    transform: ExportTransform | None = None,
    name: str = "character",
    strands: Strands | None = None,
) -> Path:
    """Write ``mesh`` as an OBJ file with an MTL material and its texture beside it.

    Parameters
    ----------
    path : path-like
        The ``.obj`` file. The material goes to the same name with ``.mtl``.
    mesh : Mesh
        Image-space mesh; ``uv`` (v up, as OBJ wants) and ``normals`` are written when present.
    texture_path : path-like, optional
        An image file to use as the diffuse texture; copied beside the OBJ unless it is already
        there. Mind that viewers ignore EXIF orientation: pass an upright image (or use
        ``texture_image``) when the UVs come from the decoded photo.
    texture_image : (h, w, 3|4) uint8 or float array in [0, 1], optional
        Pixels to save as ``<stem>.png`` and use as the texture (instead of ``texture_path``).
    transform : ExportTransform, optional
        Image space -> metres (see :func:`lifelike.io.units.export_transform`); None writes the
        coordinates as they are.
    name : str
        Object and material name.
    strands : Strands, optional
        Hair as a second object ``hair`` of polylines (``l`` elements, Blender imports them as
        edges); its points follow the mesh's vertices, so the mesh's vertex numbers are unchanged.

    Returns
    -------
    Path
        The OBJ path. Every file is written atomically (:mod:`lifelike.io.atomic`).
    """
    path = Path(path)
    if texture_path is not None and texture_image is not None:
        raise ValueError("give texture_path or texture_image, not both")
    vertices, normals, uv, triangles = _prepare(mesh, transform)
    texture_name = _write_texture(path, texture_path, texture_image)
    mtl = path.with_suffix(".mtl")
    atomic_write_text(mtl, _mtl_text(name, texture_name, strands is not None))
    hair = np.zeros((0, 3)) if strands is None else np.asarray(strands.points, np.float64)
    if transform is not None:
        hair = transform.apply(hair)

    decimals = _decimals(np.vstack([vertices, hair]))
    token = _vertex_tokens(len(vertices), uv is not None, normals is not None)
    jobs = [lambda rows=rows: _lines(b"v", [_fixed(rows, decimals)]) for rows in _chunks(vertices)]
    jobs += [lambda rows=rows: _lines(b"v", [_fixed(rows, decimals)]) for rows in _chunks(hair)]
    jobs += [lambda rows=rows: _lines(b"vt", [_fixed(rows, 8)]) for rows in _chunks(uv)]
    jobs += [lambda rows=rows: _lines(b"vn", [_fixed(rows, 4)]) for rows in _chunks(normals)]
    jobs.append(lambda: f"usemtl {name}\ns off\n".encode())
    jobs += [lambda t=t: _rows(b"f", [token[t[:, 0]], token[t[:, 1]], token[t[:, 2]]]) for t in _chunks(triangles)]
    if strands is not None:
        jobs.append(lambda: _polylines(np.asarray(strands.counts, np.int64), len(vertices)))
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(f"# lifelike\nmtllib {mtl.name}\no {name}\n".encode())
        for job in jobs:  # one chunk at a time: bounded memory
            fh.write(job())
    logger.info("wrote %s: %d vertices, %d triangles", path, len(vertices), len(triangles))
    return path


def _prepare(mesh: Mesh, transform: ExportTransform | None):
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"mesh.vertices must be (n, 3), got {vertices.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"mesh.triangles must be (m, 3), got {triangles.shape}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise ValueError("mesh.triangles index vertices that do not exist")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh.vertices contain NaN or infinite values")
    normals = None if mesh.normals is None else np.asarray(mesh.normals, dtype=np.float64)
    uv = None if mesh.uv is None else np.asarray(mesh.uv, dtype=np.float64)
    for label, arr, k in (("normals", normals, 3), ("uv", uv, 2)):
        if arr is not None and arr.shape != (len(vertices), k):
            raise ValueError(f"mesh.{label} must be ({len(vertices)}, {k}), got {arr.shape}")
    if transform is not None:
        vertices = transform.apply(vertices)
        normals = None if normals is None else transform.apply_vectors(normals)
    return vertices, normals, uv, triangles


def _write_texture(path: Path, texture_path, texture_image) -> str | None:
    if texture_image is not None:
        from PIL import Image

        target = path.with_suffix(".png")
        image = texture_pixels(texture_image)
        with atomic_path(target) as tmp:
            Image.fromarray(image).save(tmp, format="PNG", compress_level=1)  # 4x faster than 6, +25 %
        return target.name
    if texture_path is None:
        return None
    source = Path(texture_path)
    if not source.is_file():
        raise FileNotFoundError(f"texture {source} does not exist")
    target = path.parent / source.name
    if target.resolve() != source.resolve():
        with atomic_path(target) as tmp:
            try:
                shutil.copyfile(source, tmp)
            except OSError as exc:
                raise output_error(target, exc) from exc
    return target.name


def texture_pixels(image: np.ndarray) -> np.ndarray:
    """An image as ``(h, w, 3|4) uint8`` for a texture file.

    Floats are taken in [0, 1] (clipped), ``uint16`` in [0, 65535], other integers in [0, 255].
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"texture image must be (h, w, 3|4), got {image.shape}")
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        return (image >> 8).astype(np.uint8)
    if np.issubdtype(image.dtype, np.integer) or image.dtype == bool:
        return np.clip(image, 0, 255).astype(np.uint8)
    return np.clip(np.rint(np.asarray(image, np.float64) * 255.0), 0, 255).astype(np.uint8)


def _mtl_text(name: str, texture_name: str | None, hair: bool) -> str:
    lines = ["# lifelike", f"newmtl {name}", "Ka 0 0 0", "Kd 1 1 1", "Ks 0 0 0", "Ns 1", "d 1", "illum 1"]
    if texture_name is not None:
        lines.append(f"map_Kd {texture_name}")
    if hair:
        lines += ["", "newmtl hair", "Ka 0 0 0", "Kd 0.08 0.06 0.05", "Ks 0 0 0", "d 1", "illum 1"]
    return "\n".join(lines) + "\n"


def _polylines(counts: np.ndarray, offset: int) -> bytes:
    """The ``hair`` object: one ``l`` line per strand over the points after the first ``offset``."""
    n = int(counts.sum())
    if (counts < 1).any():
        raise ValueError("strands: every strand needs at least one point")
    index = _digits(np.arange(offset + 1, offset + n + 1, dtype=np.int64))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    head = np.zeros((n, 2), np.uint8)
    head[starts] = (ord("l"), 0)
    tail = np.zeros((n, 1), np.uint8)
    tail[starts + counts - 1] = ord("\n")
    table = np.concatenate([head, np.full((n, 1), ord(" "), np.uint8), index, tail], axis=1)
    return b"o hair\nusemtl hair\n" + table.tobytes().translate(None, b"\0")


def _chunks(array: np.ndarray | None) -> list[np.ndarray]:
    if array is None:
        return []
    return [array[start : start + _CHUNK] for start in range(0, len(array), _CHUNK)]


def _decimals(values: np.ndarray) -> int:
    largest = float(np.abs(values).max()) if values.size else 1.0
    magnitude = int(np.floor(np.log10(largest))) + 1 if largest > 0 else 1
    return int(np.clip(_SIGNIFICANT - magnitude, 0, 12))


def _digits(values: np.ndarray, *, blank: bool = True) -> np.ndarray:
    """ASCII digits of non-negative ints ``(...)`` -> ``(..., 4 g) uint8``.

    Four digits at a time, through a table of their ASCII bytes (one ``uint32`` each). With
    ``blank`` the leading zeros are 0 bytes (dropped by :func:`_lines`); without, every group is
    zero-padded (the fraction of a fixed-point number).
    """
    top = int(values.max()) if values.size else 0
    groups = max(1, -(-len(str(top)) // 4))
    out = np.empty(values.shape + (groups,), dtype=np.uint32)
    _words(values, out, blank)
    return out.view(np.uint8).reshape(values.shape + (4 * groups,))


def _words(values: np.ndarray, out: np.ndarray, blank: bool) -> None:
    """Write the digit groups of ``values`` into ``out (..., groups) uint32`` (see :func:`_digits`)."""
    groups = out.shape[-1]
    rest = values.astype(np.int32 if groups <= 2 else np.int64)
    for k in range(groups):  # k = 0 is the units group
        index = rest % 10000
        if blank:
            # above the leading group: the padded table; the leading group: the blanked one
            index += np.where(values >= 10000 ** (k + 1), 0, 10000 if k else 20000).astype(index.dtype)
        out[..., groups - 1 - k] = _GROUPS[index]
        rest //= 10000


_SIGN = np.frombuffer(b" \0\0\0 -\0\0", dtype=np.uint32)
_DOT = np.frombuffer(b".\0\0\0", dtype=np.uint32)[0]


def _fixed(values: np.ndarray, decimals: int) -> np.ndarray:
    """Fixed-point text of ``(n, k)`` floats -> ``(n, width)`` uint8 with 0 bytes as padding.

    ``decimals`` is rounded up to a multiple of 4 (the digit groups of :func:`_digits`). The
    text is assembled as ``uint32`` words: sign, integer groups, point, fraction groups.
    """
    n, k = values.shape
    decimals = 4 * -(-decimals // 4)
    scale = float(10**decimals)
    q = np.rint(values * scale)  # exact integers in float64 for every magnitude a mesh has
    magnitude = np.abs(q)
    whole = np.floor(magnitude / scale)
    frac = magnitude - whole * scale
    top = int(whole.max()) if whole.size else 0
    int_groups = max(1, -(-len(str(top)) // 4))
    words = np.empty((n, k, 1 + int_groups + (1 + decimals // 4 if decimals else 0)), np.uint32)
    words[..., 0] = _SIGN[(q < 0).view(np.uint8)]
    _words(whole.astype(np.int64), words[..., 1 : 1 + int_groups], blank=True)
    if decimals:
        words[..., 1 + int_groups] = _DOT
        _words(frac.astype(np.int64), words[..., 2 + int_groups :], blank=False)
    return words.view(np.uint8).reshape(n, -1)


def _vertex_tokens(n: int, has_uv: bool, has_normals: bool) -> np.ndarray:
    """``(n, width)`` uint8 text of each vertex reference in a face: ``a``, ``a/a``, ``a//a`` or ``a/a/a``.

    Right-aligned with spaces (OBJ separates by any whitespace), so the face lines need no
    padding removal: the largest table of the file is written as it is.
    """
    n_digits = len(str(max(n, 1)))
    parts = 1 + int(has_uv or has_normals) + int(has_normals)
    width = 1 + parts * n_digits + (parts - 1) + (1 if has_normals and not has_uv else 0)
    out = np.full((n, width), ord(" "), np.uint8)
    index = np.arange(1, n + 1, dtype=np.int64)
    low = 1
    for d in range(1, n_digits + 1):  # indices with d digits form one contiguous run
        high = min(n, 10**d - 1)
        if high < low:
            continue
        run = slice(low - 1, high)
        digits = _digits(index[run])[:, -d:]
        slash = np.full((high - low + 1, 1), ord("/"), np.uint8)
        token = [digits]
        if has_uv or has_normals:
            token += [slash, digits if has_uv else np.zeros((high - low + 1, 0), np.uint8)]
        if has_normals:
            token += [slash, digits]
        token = np.concatenate(token, axis=1)
        out[run, width - token.shape[1] :] = token
        low = high + 1
    return out


def _rows(keyword: bytes, fields: list[np.ndarray]) -> bytes:
    """Join ``keyword``, the fixed-width ``(n, w_i)`` fields and a newline per row (no padding to drop)."""
    n = len(fields[0])
    head = np.frombuffer(keyword, np.uint8)[None, :].repeat(n, axis=0)
    return np.concatenate([head, *fields, np.full((n, 1), ord("\n"), np.uint8)], axis=1).tobytes()


def _lines(keyword: bytes, fields: list[np.ndarray]) -> bytes:
    """Join ``keyword``, the ``(n, w_i)`` padded fields and a newline per row; drop the padding."""
    n = len(fields[0])
    head = np.frombuffer(keyword, np.uint8)[None, :].repeat(n, axis=0)
    table = np.concatenate([head, *fields, np.full((n, 1), ord("\n"), np.uint8)], axis=1).ravel()
    return table.tobytes().translate(None, b"\0")


# ------------------------------------------------------------------------------------ reader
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
    path = existing_file(path)
    lines = _ObjLines(read_bytes(path))
    vertices = _read_rows(lines, 1, 3, "v", path)
    face_lines = None
    if group is not None:
        owner, names = lines.names()
        wanted = [i for i, name in enumerate(names) if name == group]
        face_lines = np.flatnonzero((lines.kind == 4) & np.isin(owner, wanted))
        if not len(face_lines):
            raise MeshInputError(f"{path}: no faces in group {group!r} (groups: {', '.join(sorted(set(names)))[:200]}); check the name")
    n_faces = lines.count(4) if face_lines is None else len(face_lines)
    corners, lengths = _face_corners(lines.text(4, face_lines), n_faces, path)
    triangles = polygon_fans(corners[:, 0], lengths, len(vertices))
    uv = normals = None
    if (corners[:, 1] != 0).all():
        uv = _per_vertex(corners[:, 0], corners[:, 1], _read_rows(lines, 2, 2, "vt", path), len(vertices), "texture coordinate", path)
    if (corners[:, 2] != 0).all():
        normals = _per_vertex(corners[:, 0], corners[:, 2], _read_rows(lines, 3, 3, "vn", path), len(vertices), "normal", path)
    return validate_mesh(Mesh(vertices, triangles, normals, uv), path, drop_degenerate=drop_degenerate)


def _read_rows(lines: _ObjLines, kind: int, width: int, what: str, path: Path) -> np.ndarray:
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

