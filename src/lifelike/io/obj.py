"""Wavefront OBJ + MTL writer, with the photo as the texture.

The vertex order is never changed: vertex ``i`` of the :class:`~lifelike.types.Mesh` is ``v``
line ``i`` of the file, and so are its ``vt`` and ``vn`` lines (faces use ``a/a/a``). Text is
formatted by vectorised digit arithmetic instead of Python's ``%`` per number: a 1M-vertex,
2M-triangle mesh is written in about a second instead of a minute (``benchmarks/export.py``).
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np

from lifelike.io.atomic import atomic_path, atomic_write_text, output_error
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh, Strands

__all__ = ["write_obj", "texture_pixels"]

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
