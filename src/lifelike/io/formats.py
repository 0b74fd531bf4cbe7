"""The one table of mesh formats the product reads: file suffix -> reader.

Every reader returns a :class:`~lifelike.types.Mesh` in the file's own coordinates (pass
``transform`` to :func:`read_mesh` to map export-space files back to image space), keeps the
file's vertex order, splits polygons into triangle fans, and validates the result
(:func:`validate_mesh`): an empty mesh, NaN/infinite coordinates, indices out of range and
degenerate triangles raise :class:`~lifelike.errors.MeshInputError` with a message that names the
file and the fix. No other exception type escapes for a malformed file.
"""

from __future__ import annotations

import os
from typing import Callable

from lifelike.errors import InputFileError
from lifelike.io._validate import existing_file, validate_mesh
from lifelike.io.gltf import read_glb
from lifelike.io.obj import read_obj
from lifelike.io.ply import read_ply
from lifelike.io.units import ExportTransform
from lifelike.io.usd import read_usd
from lifelike.types import Mesh

__all__ = ["read_mesh", "validate_mesh", "MESH_SUFFIXES"]

def _mesh_of(read_scene: Callable) -> Callable[..., Mesh]:
    """The mesh reader of a scene reader (glTF, USD): the scene's triangle mesh."""
    return lambda path, **options: read_scene(path, **options).mesh


#: Each suffix's reader of a triangle mesh (``drop_degenerate`` as in :func:`validate_mesh`).
_READERS: dict[str, Callable[..., Mesh]] = {
    ".obj": read_obj,
    ".ply": read_ply,
    **dict.fromkeys((".glb", ".gltf"), _mesh_of(read_glb)),
    **dict.fromkeys((".usd", ".usda", ".usdc", ".usdz"), _mesh_of(read_usd)),
}
MESH_SUFFIXES = tuple(_READERS)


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
    path = existing_file(path)
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        raise InputFileError(f"{path}: unsupported mesh format {suffix!r}; give one of {', '.join(MESH_SUFFIXES)}")
    mesh = _READERS[suffix](path, drop_degenerate=drop_degenerate)
    if transform is None:
        return mesh
    normals = None if mesh.normals is None else transform.apply_vectors(mesh.normals)
    return Mesh(transform.invert(mesh.vertices), mesh.triangles, normals, mesh.uv, mesh.pixel)

