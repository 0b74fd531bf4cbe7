"""glTF 2.0 binary (GLB) writer and reader (issues 2, 4, 5 and 7).

One file carries the whole character: the face mesh with the photo texture, the normal map and
per-vertex tangents; the expression blendshapes as named morph targets (sparse accessors where most
vertices stay still); the hair strands as a ``LINES`` primitive with custom ``_WIDTH`` and
``_REGION`` attributes and the *same* morph target names, so one slider moves skin and beard; and
an optional morph-weight animation. The JSON model is built with pygltflib; the binary chunk is
laid out here (4-byte aligned views), so the bytes are the same on every run.
"""

from __future__ import annotations

import io
import logging
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib as g

from lifelike import __version__
from lifelike.io.atomic import atomic_write_bytes
from lifelike.io.obj import texture_pixels
from lifelike.io.units import ExportTransform
from lifelike.render import vertex_normals
from lifelike.types import Mesh, Strands
from lifelike.vectors import unit_rows

__all__ = ["GltfTexture", "MorphAnimation", "GltfScene", "write_glb", "glb_bytes", "vertex_tangents", "read_glb"]

logger = logging.getLogger(__name__)

_FLOAT, _UINT, _USHORT, _UBYTE, _SHORT, _BYTE = 5126, 5125, 5123, 5121, 5122, 5120
_ARRAY, _ELEMENTS = 34962, 34963
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}
#: Deltas at most this long (metres in export space) count as "does not move" for sparse storage.
SPARSE_TOLERANCE = 1e-7


@dataclass(frozen=True)
class GltfTexture:
    """An image for a material slot.

    Attributes
    ----------
    image : (h, w, 3|4) array (see :func:`lifelike.io.obj.texture_pixels`), or bytes
        Pixels, or an already encoded PNG/JPEG file.
    name : str
    mime_type : str or None
        ``"image/png"`` or ``"image/jpeg"``: how to encode an array (PNG by default); for bytes
        it is read from the file's magic number when None. JPEG (quality 92) is 10x smaller and
        50x faster to encode for a photo; keep PNG for normal maps (no block artefacts).
    png_level : int
        zlib level of PNG encoding: 1 (default) encodes a 16 MP photo in 1.1 s against 5.1 s at
        level 6, for a 25 % larger file.
    """

    image: np.ndarray | bytes
    name: str = "texture"
    mime_type: str | None = None
    png_level: int = 1

    def encoded(self) -> tuple[bytes, str]:
        """The encoded file and its MIME type."""
        if isinstance(self.image, (bytes, bytearray)):
            data = bytes(self.image)
            if data.startswith(b"\x89PNG"):
                return data, "image/png"
            if data.startswith(b"\xff\xd8"):
                return data, "image/jpeg"
            raise ValueError(f"texture {self.name!r}: bytes are neither PNG nor JPEG")
        from PIL import Image

        array = texture_pixels(self.image)
        out = io.BytesIO()
        if self.mime_type == "image/jpeg":
            Image.fromarray(array[..., :3]).save(out, format="JPEG", quality=92)
            return out.getvalue(), "image/jpeg"
        Image.fromarray(array).save(out, format="PNG", compress_level=self.png_level)
        return out.getvalue(), "image/png"


@dataclass(frozen=True)
class MorphAnimation:
    """Morph-target weights over time (a glTF animation of node ``weights``).

    Attributes
    ----------
    times : (f,) float64
        Key times in seconds, strictly increasing.
    weights : (f, K) float64
        Weight of each named target at each key.
    names : tuple of str
        The ``K`` target names (targets of the mesh not named here stay at 0).
    name : str
        Animation name.
    rotations : (f, 4) float64, optional
        Rotation of the root node at each key, unit quaternions ``(x, y, z, w)`` in export space
        (glTF's order): the head's motion beside the expression.
    translations : (f, 3) float64, optional
        Translation of the root node at each key, export units (metres).
    """

    times: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    name: str = "expressions"
    rotations: np.ndarray | None = None
    translations: np.ndarray | None = None

    def __post_init__(self):
        t, w = np.asarray(self.times, np.float64), np.asarray(self.weights, np.float64)
        if t.ndim != 1 or len(t) == 0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
            raise ValueError("animation times must be a non-empty, strictly increasing (f,) array")
        if w.shape != (len(t), len(self.names)) or not np.all(np.isfinite(w)):
            raise ValueError(f"animation weights must be finite ({len(t)}, {len(self.names)}), got {w.shape}")
        for label, value, width in (("rotations", self.rotations, 4), ("translations", self.translations, 3)):
            if value is not None:
                v = np.asarray(value, np.float64)
                if v.shape != (len(t), width) or not np.all(np.isfinite(v)):
                    raise ValueError(f"animation {label} must be finite ({len(t)}, {width}), got {v.shape}")
        if self.rotations is not None and np.any(np.abs(np.linalg.norm(self.rotations, axis=1) - 1) > 1e-3):
            raise ValueError("animation rotations must be unit quaternions (x, y, z, w)")


@dataclass(frozen=True)
class GltfScene:
    """What :func:`read_glb` found in a file (coordinates as in the file, node transforms applied).

    Attributes
    ----------
    mesh : Mesh
        The triangle mesh (the one with the most morph targets; its primitives merged).
    morph_targets : dict of str -> (n, 3) float64
        Position deltas by name, in the file's order.
    strands : Strands or None
        Hair from a ``LINES`` primitive (widths from ``_WIDTH``, region from ``_REGION``).
    strand_morph_targets : dict of str -> (P, 3) float64
    animation : MorphAnimation or None
        The first animation of the mesh's node weights.
    extras : dict
        The scene's extras.
    images : tuple of bytes
        The encoded images of the file.
    """

    mesh: Mesh
    morph_targets: dict = field(default_factory=dict)
    strands: Strands | None = None
    strand_morph_targets: dict = field(default_factory=dict)
    animation: MorphAnimation | None = None
    extras: dict = field(default_factory=dict)
    images: tuple = ()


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


class _Builder:
    """Collects the binary chunk, its buffer views and accessors."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[g.BufferView] = []
        self.accessors: list[g.Accessor] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        self.views.append(g.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target))
        pad = -len(data) % 4
        self.chunks += [data, b"\0" * pad]
        self.size += len(data) + pad
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, component: int, *, target=None, bounds=False, name=None) -> int:
        array = np.ascontiguousarray(array)
        k = 1 if array.ndim == 1 else array.shape[1]
        acc = g.Accessor(bufferView=self.view(array.tobytes(), target), componentType=component,
                         count=len(array), type=_TYPES[k], name=name)  # fmt: skip
        if bounds:
            acc.min, acc.max = _bounds(array)
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def indices(self, flat: np.ndarray, n_vertices: int) -> int:
        small = n_vertices <= 65535  # 65535 itself is the primitive-restart value
        return self.accessor(flat.astype(np.uint16 if small else np.uint32), _USHORT if small else _UINT, target=_ELEMENTS)

    def delta(self, delta: np.ndarray, tolerance: float, name: str, sparse: bool = True) -> int:
        """A morph-target POSITION accessor: sparse when that is smaller than dense (and allowed)."""
        d = np.array(delta, dtype=np.float32)
        still = np.einsum("ij,ij->i", d, d) <= np.float32(tolerance) ** 2
        d[still] = 0.0
        moving = np.flatnonzero(~still)
        index_size = 2 if len(d) <= 65536 else 4
        if not sparse or len(moving) * (12 + index_size) >= len(d) * 12:
            return self.accessor(d, _FLOAT, target=_ARRAY, bounds=True, name=name)
        acc = g.Accessor(componentType=_FLOAT, count=len(d), type="VEC3", name=name, byteOffset=None)
        values = np.ascontiguousarray(d[moving])
        # the untouched vertices contribute their zeros to the bounds
        acc.min, acc.max = _bounds(values if len(moving) == len(d) else np.vstack([values, np.zeros((1, 3), np.float32)]))
        if len(moving):  # no bufferView and no sparse: all zeros (a target that moves nothing)
            index_type = (np.uint16, _USHORT) if index_size == 2 else (np.uint32, _UINT)
            acc.sparse = g.Sparse(
                count=len(moving),
                indices=g.AccessorSparseIndices(bufferView=self.view(moving.astype(index_type[0]).tobytes()), componentType=index_type[1]),
                values=g.AccessorSparseValues(bufferView=self.view(values.tobytes())),
            )
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _bounds(array: np.ndarray) -> tuple[list, list]:
    a = array.reshape(len(array), -1)
    if np.issubdtype(a.dtype, np.integer):
        return [int(x) for x in a.min(axis=0)], [int(x) for x in a.max(axis=0)]
    return [float(x) for x in a.min(axis=0)], [float(x) for x in a.max(axis=0)]


def write_glb(
    path: os.PathLike | str,
    mesh: Mesh,
    *,
    transform: ExportTransform | None = None,
    base_color: GltfTexture | None = None,
    normal_map: GltfTexture | None = None,
    morph_targets: dict[str, np.ndarray] | None = None,
    strands: Strands | None = None,
    strand_morph_targets: dict[str, np.ndarray] | None = None,
    animation: MorphAnimation | None = None,
    extras: dict | None = None,
    name: str = "character",
    hair_color: tuple[float, float, float] = (0.08, 0.06, 0.05),
    extra_meshes: dict[str, Mesh] | None = None,
    extra_morph_targets: dict[str, dict[str, np.ndarray]] | None = None,
    sparse_tolerance: float = SPARSE_TOLERANCE,
    sparse: bool = True,
    morph_normals: bool = False,
) -> Path:
    """Write the character as a binary glTF 2.0 file, atomically.

    The parameters after ``path`` are those of :func:`glb_bytes`, which documents them.

    Returns
    -------
    Path
    """
    data = glb_bytes(
        mesh, transform=transform, base_color=base_color, normal_map=normal_map, morph_targets=morph_targets,
        strands=strands, strand_morph_targets=strand_morph_targets, animation=animation, extras=extras, name=name,
        hair_color=hair_color, extra_meshes=extra_meshes, extra_morph_targets=extra_morph_targets,
        sparse_tolerance=sparse_tolerance, sparse=sparse, morph_normals=morph_normals,
    )  # fmt: skip
    path = Path(path)
    atomic_write_bytes(path, data)
    logger.info("wrote %s (%d bytes)", path, len(data))
    return path


def glb_bytes(
    mesh: Mesh,
    *,
    transform: ExportTransform | None = None,
    base_color: GltfTexture | None = None,
    normal_map: GltfTexture | None = None,
    morph_targets: dict[str, np.ndarray] | None = None,
    strands: Strands | None = None,
    strand_morph_targets: dict[str, np.ndarray] | None = None,
    animation: MorphAnimation | None = None,
    extras: dict | None = None,
    name: str = "character",
    hair_color: tuple[float, float, float] = (0.08, 0.06, 0.05),
    extra_meshes: dict[str, Mesh] | None = None,
    extra_morph_targets: dict[str, dict[str, np.ndarray]] | None = None,
    sparse_tolerance: float = SPARSE_TOLERANCE,
    sparse: bool = True,
    morph_normals: bool = False,
) -> bytes:
    """The GLB file of a character, as bytes (the same inputs give the same bytes).

    Parameters
    ----------
    mesh : Mesh
        Image-space face mesh; vertex order is kept. ``normals`` (recomputed where missing or not
        unit) and ``uv`` (v flipped for glTF) are written as NORMAL and TEXCOORD_0.
    transform : ExportTransform, optional
        Image space -> metres, Y up (:func:`lifelike.io.units.export_transform`); None writes
        coordinates as they are. Deltas and strand widths are mapped with it too.
    base_color, normal_map : GltfTexture, optional
        The material's base colour (the photo) and tangent-space normal map; with a normal map,
        TANGENT is written (:func:`vertex_tangents` in export space). Both need ``mesh.uv``.
    morph_targets : dict of str -> (n, 3) float, optional
        Image-space position deltas (blendshapes), named in ``mesh.extras.targetNames`` and the
        primitive's extras. Stored sparse where that is smaller (Eq. (4.7): ``v(a) = v(0) + d(a)``).
    strands : Strands, optional
        Hair as a second mesh ``hair``: one ``LINES`` primitive (a segment between consecutive
        points of each strand), with ``_WIDTH`` (metres, per point) and ``_REGION`` (float label,
        per point) attributes, and ``COLOR_0`` (linear RGB, each strand's colour at its points)
        when ``strands.colors`` is given.
    strand_morph_targets : dict of str -> (P, 3) float, optional
        Strand point deltas per target (Eq. (5.1)): morph targets of the hair primitive, with
        names from ``morph_targets`` so that viewers drive both with one weight.
    animation : MorphAnimation, optional
        Weights over time for the targets by name, for both meshes.
    extras : dict, optional
        JSON-serialisable data stored in the scene's extras.
    name : str
        Name of the root node and the face mesh.
    hair_color : (3,) float
        Base colour factor of the hair material (linear RGB).
    extra_meshes : dict of str -> Mesh, optional
        More image-space triangle meshes (e.g. ``"coarse"``, hair cards), each its own mesh and
        node with that name; textured with the photo when it has ``uv``, else a plain skin colour.
    extra_morph_targets : dict of str -> dict of str -> (n_i, 3) float, optional
        Morph targets of the extra meshes, by mesh name (the animation drives them by name too).
    sparse_tolerance : float
        Delta length (export units) below which a vertex counts as not moving.
    sparse : bool
        Allow sparse accessors for morph targets (False: always dense, for comparison).
    morph_normals : bool
        Also store NORMAL deltas per target (the change of the area-weighted vertex normals), so
        viewers that use them (three.js) shade an expression with its own normals. Blender
        recomputes normals and ignores them.

    Returns
    -------
    bytes
    """
    tf = transform
    storage = (sparse_tolerance, sparse, morph_normals)
    b = _Builder()
    gltf = g.GLTF2(asset=g.Asset(generator=f"lifelike {__version__}", version="2.0"))
    if mesh.uv is None and (base_color is not None or normal_map is not None):
        raise ValueError("textures need texture coordinates: the mesh has no uv")
    skin = _material(gltf, b, base_color, normal_map)
    names = _add_surface(gltf, b, name, mesh, morph_targets or {}, tf, skin, normal_map is not None, storage)
    gltf.nodes[-1].name = f"{name}_face"
    animated = [(0, names)]
    if strands is not None and strands.n_strands:
        hair_names = _add_hair(gltf, b, strands, strand_morph_targets or {}, names, tf, hair_color, storage)
        animated.append((len(gltf.nodes) - 1, hair_names))
    extra_targets = extra_morph_targets or {}
    unknown = set(extra_targets) - set(extra_meshes or {})
    if unknown:
        raise ValueError(f"extra_morph_targets for meshes that are not in extra_meshes: {sorted(unknown)}")
    flat_skin = None
    for key, part in (extra_meshes or {}).items():
        if part.uv is not None and base_color is not None:
            # The photo texture without the normal map: an extra mesh (the viewer's "coarse") must
            # not borrow the main surface's detail, and a normal map would need its own tangents.
            if flat_skin is None:
                flat_skin = skin if normal_map is None else _flat_skin_material(gltf, skin)
            plain = flat_skin
        else:
            plain = _plain_material(gltf, key, (0.75, 0.6, 0.5))
        part_names = _add_surface(gltf, b, key, part, extra_targets.get(key, {}), tf, plain, False, storage)
        animated.append((len(gltf.nodes) - 1, part_names))
    gltf.nodes.append(g.Node(name=name, children=list(range(len(gltf.nodes)))))
    gltf.scenes.append(g.Scene(name=name, nodes=[len(gltf.nodes) - 1], extras=_jsonable(dict(extras or {}))))
    gltf.scene = 0
    if animation is not None:
        _add_animation(gltf, b, animation, animated)
        _add_root_motion(gltf, b, animation, len(gltf.nodes) - 1)

    gltf.buffers.append(g.Buffer(byteLength=b.size))
    gltf.bufferViews = b.views
    gltf.accessors = b.accessors
    # the container is laid out here (pygltflib would copy the binary chunk twice more)
    text = gltf.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + b.size
    head = [b"glTF", struct.pack("<II", 2, total), struct.pack("<I", len(text)), b"JSON", text, struct.pack("<I", b.size), b"BIN\0"]
    return b"".join(head + b.chunks)


def _add_surface(gltf, b: _Builder, name: str, mesh: Mesh, targets: dict, tf, material: int, tangents: bool, storage) -> list[str]:
    """One triangle mesh (and its node): positions, normals, uv, tangents, morph targets."""
    vertices = np.asarray(mesh.vertices, np.float64)
    triangles = np.asarray(mesh.triangles, np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"mesh {name!r} must have (n, 3) vertices and (m, 3) triangles, got {vertices.shape}, {triangles.shape}")
    if not np.all(np.isfinite(vertices)) or (triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices))):
        raise ValueError(f"mesh {name!r} has non-finite vertices or triangle indices out of range")
    positions = vertices if tf is None else tf.apply(vertices)
    normals = _export_normals(mesh, positions, triangles, tf)
    attributes = g.Attributes(
        POSITION=b.accessor(positions.astype(np.float32), _FLOAT, target=_ARRAY, bounds=True),
        NORMAL=b.accessor(normals.astype(np.float32), _FLOAT, target=_ARRAY),
    )
    if mesh.uv is not None:
        uv = np.asarray(mesh.uv, np.float64)
        attributes.TEXCOORD_0 = b.accessor(np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]).astype(np.float32), _FLOAT, target=_ARRAY)
        if tangents:
            attributes.TANGENT = b.accessor(vertex_tangents(positions, normals, uv, triangles).astype(np.float32), _FLOAT, target=_ARRAY)
    primitive = g.Primitive(attributes=attributes, indices=b.indices(triangles.reshape(-1), len(vertices)), mode=g.TRIANGLES, material=material)
    tolerance, sparse, morph_normals = storage
    _add_targets(b, primitive, targets, len(vertices), tf, tolerance, sparse, (positions, triangles) if morph_normals else None)
    names = list(targets)
    gltf.meshes.append(g.Mesh(name=name, primitives=[primitive], weights=[0.0] * len(names), extras=_names_extras(names)))
    gltf.nodes.append(g.Node(name=name, mesh=len(gltf.meshes) - 1))
    return names


def _plain_material(gltf, name: str, color) -> int:
    pbr = g.PbrMetallicRoughness(baseColorFactor=[*map(float, color), 1.0], metallicFactor=0.0, roughnessFactor=0.7)
    gltf.materials.append(g.Material(name=name, pbrMetallicRoughness=pbr))
    return len(gltf.materials) - 1


def _jsonable(value):
    """``value`` with numpy scalars and arrays turned into JSON types (extras come from results)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None  # JSON has no NaN
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise ValueError(f"extras must be JSON data, got {type(value).__name__}")


def _export_normals(mesh: Mesh, positions: np.ndarray, triangles: np.ndarray, tf) -> np.ndarray:
    """Unit normals in export space: the mesh's own, geometric ones where missing or not unit."""
    if mesh.normals is None:
        normals = vertex_normals(positions, triangles)
    else:
        given = np.asarray(mesh.normals, np.float64)
        normals = given if tf is None else tf.apply_vectors(given)
        length = np.sqrt(np.einsum("ij,ij->i", normals, normals))
        bad = ~(np.abs(length - 1.0) < 1e-3)
        normals = normals / np.where(bad, 1.0, length)[:, None]
        if bad.any():  # the validator rejects non-unit normals: use the surface's there
            normals[bad] = vertex_normals(positions, triangles)[bad]
    unused = np.einsum("ij,ij->i", normals, normals) < 0.25  # vertices in no triangle: any unit vector
    normals[unused] = (0.0, 0.0, 1.0)
    return normals


def _names_extras(names: list[str]) -> dict:
    return {"targetNames": list(names)} if names else {}


def _add_targets(b: _Builder, primitive, deltas: dict, n: int, tf, tolerance: float, sparse: bool, surface=None) -> None:
    """Morph targets of ``primitive``; with ``surface = (positions, triangles)`` NORMAL deltas too."""
    primitive.extras = _names_extras(list(deltas))
    shading = None if surface is None else _NormalDeltas(*surface)
    for key, delta in deltas.items():
        d = np.asarray(delta, np.float64)
        if d.shape != (n, 3) or not np.all(np.isfinite(d)):
            raise ValueError(f"morph target {key!r} must be finite ({n}, 3), got {d.shape}")
        d = d if tf is None else tf.apply_offsets(d)
        target = g.Attributes(POSITION=b.delta(d, tolerance, key, sparse))
        if shading is not None:
            target.NORMAL = b.delta(shading(d, tolerance), 1e-6, f"{key}_normal", sparse)
        primitive.targets.append(target)


class _NormalDeltas:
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


def _material(gltf, b: _Builder, base_color, normal_map) -> int:
    pbr = g.PbrMetallicRoughness(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=0.7)
    skin = g.Material(name="skin", pbrMetallicRoughness=pbr, doubleSided=False)
    if base_color is not None or normal_map is not None:
        gltf.samplers.append(g.Sampler(magFilter=9729, minFilter=9987, wrapS=33071, wrapT=33071))
    if base_color is not None:
        pbr.baseColorTexture = g.TextureInfo(index=_texture(gltf, b, base_color))
    if normal_map is not None:
        skin.normalTexture = g.NormalMaterialTexture(index=_texture(gltf, b, normal_map), scale=1.0)
    gltf.materials.append(skin)
    return len(gltf.materials) - 1


def _flat_skin_material(gltf, skin: int) -> int:
    """A copy of the skin material that shares its base colour texture but has no normal map."""
    source = gltf.materials[skin]
    pbr = g.PbrMetallicRoughness(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=0.7,
                                 baseColorTexture=source.pbrMetallicRoughness.baseColorTexture)
    gltf.materials.append(g.Material(name="skin_without_detail", pbrMetallicRoughness=pbr, doubleSided=False))
    return len(gltf.materials) - 1


def _texture(gltf, b: _Builder, texture: GltfTexture) -> int:
    data, mime = texture.encoded()
    gltf.images.append(g.Image(name=texture.name, bufferView=b.view(data), mimeType=mime))
    gltf.textures.append(g.Texture(name=texture.name, sampler=0, source=len(gltf.images) - 1))
    return len(gltf.textures) - 1


def _add_hair(gltf, b: _Builder, strands: Strands, deltas: dict, face_names: list, tf, color, storage) -> list[str]:
    points = np.asarray(strands.points, np.float64)
    counts = np.asarray(strands.counts, np.int64)
    if counts.sum() != len(points) or len(strands.widths) != len(points) or len(strands.region) != len(counts):
        raise ValueError("strands: counts must sum to the points, widths be per point and region per strand")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    first = np.arange(len(points))
    last_of_strand = np.zeros(len(points), bool)
    last_of_strand[starts + counts - 1] = True
    segment_start = first[~last_of_strand]
    lines = np.column_stack([segment_start, segment_start + 1]).reshape(-1)
    region = np.repeat(np.asarray(strands.region, np.float32), counts)
    positions = points if tf is None else tf.apply(points)
    widths = np.asarray(strands.widths, np.float64) if tf is None else tf.apply_lengths(strands.widths)
    attributes = g.Attributes(POSITION=b.accessor(positions.astype(np.float32), _FLOAT, target=_ARRAY, bounds=True))
    setattr(attributes, "_WIDTH", b.accessor(widths.astype(np.float32), _FLOAT, target=_ARRAY))
    setattr(attributes, "_REGION", b.accessor(region, _FLOAT, target=_ARRAY))
    colors = np.asarray(strands.colors, np.float64)
    if colors.shape == (len(counts), 3):
        # Per-strand colour from the photo (linear RGB); the material then stays white so that
        # base colour x COLOR_0 is the strand's own colour.
        attributes.COLOR_0 = b.accessor(np.clip(np.repeat(colors, counts, axis=0), 0, 1).astype(np.float32), _FLOAT,
                                        target=_ARRAY)
        color = (1.0, 1.0, 1.0)
    material = _plain_material(gltf, "hair", color)
    primitive = g.Primitive(attributes=attributes, indices=b.indices(lines, len(points)), mode=g.LINES, material=material)
    # the face's order first, so that index k means the same expression on both meshes
    ordered = {k: deltas[k] for k in face_names if k in deltas} | {k: v for k, v in deltas.items() if k not in face_names}
    _add_targets(b, primitive, ordered, len(points), tf, *storage[:2])
    names = list(ordered)
    gltf.meshes.append(g.Mesh(name="hair", primitives=[primitive], weights=[0.0] * len(names), extras=_names_extras(names)))
    gltf.nodes.append(g.Node(name="hair", mesh=len(gltf.meshes) - 1))
    return names


def _add_animation(gltf, b: _Builder, animation: MorphAnimation, nodes: list[tuple[int, list[str]]]) -> None:
    known = set().union(*(set(n) for _, n in nodes))
    missing = [k for k in animation.names if k not in known]
    if missing:
        raise ValueError(f"animation names {missing[:5]} are not morph targets")
    times = np.asarray(animation.times, np.float32)
    weights = np.asarray(animation.weights, np.float64)
    column = {k: i for i, k in enumerate(animation.names)}
    anim = g.Animation(name=animation.name)
    time_accessor = b.accessor(times, _FLOAT, bounds=True, name="time")
    for node, names in nodes:
        if not names:
            continue
        w = np.zeros((len(times), len(names)), np.float32)
        for j, k in enumerate(names):
            if k in column:
                w[:, j] = weights[:, column[k]]
        anim.samplers.append(g.AnimationSampler(input=time_accessor, output=b.accessor(w.reshape(-1), _FLOAT), interpolation="LINEAR"))
        anim.channels.append(g.AnimationChannel(sampler=len(anim.samplers) - 1, target=g.AnimationChannelTarget(node=node, path="weights")))
    gltf.animations.append(anim)


def _add_root_motion(gltf, b: _Builder, animation: MorphAnimation, root: int) -> None:
    """The root node's rotation and translation keys as channels of the same (last) animation,
    sharing its time accessor (LINEAR: glTF interpolates rotations by slerp)."""
    anim = gltf.animations[-1]
    if not anim.samplers:
        return
    time_accessor = anim.samplers[0].input
    for path, keys in (("rotation", animation.rotations), ("translation", animation.translations)):
        if keys is None:
            continue
        values = np.asarray(keys, np.float64)
        if path == "rotation":
            values = values / np.linalg.norm(values, axis=1, keepdims=True)
        output = b.accessor(values.astype(np.float32), _FLOAT)  # VEC4 rotations, VEC3 translations
        anim.samplers.append(g.AnimationSampler(input=time_accessor, output=output, interpolation="LINEAR"))
        anim.channels.append(g.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                target=g.AnimationChannelTarget(node=root, path=path)))


def read_glb(path: os.PathLike | str, *, require_targets: bool = False) -> GltfScene:
    """Read a ``.glb`` / ``.gltf`` file; see :func:`lifelike.io.meshfile.read_glb` (all readers live there)."""
    from lifelike.io.meshfile import read_glb as _read

    return _read(path, require_targets=require_targets)
