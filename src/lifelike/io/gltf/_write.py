"""The glTF 2.0 binary (GLB) writer.

What goes where in the file is documented in :mod:`lifelike.io.gltf` and :func:`glb_bytes`. The
JSON model is built with pygltflib; the binary chunk is laid out here (4-byte aligned views), so
the same export gives the same bytes on every run.
"""

from __future__ import annotations

import io
import logging
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib as g

from lifelike import __version__
from lifelike.io._validate import check_strands
from lifelike.io.atomic import atomic_write_bytes
from lifelike.io.gltf._geometry import NormalDeltas, vertex_tangents
from lifelike.io.jsondata import jsonable
from lifelike.io.obj import texture_pixels
from lifelike.io.scene import CharacterExport, MorphAnimation
from lifelike.render import vertex_normals
from lifelike.types import Mesh, Strands

__all__ = ["GltfTexture", "write_glb", "glb_bytes"]

logger = logging.getLogger(__name__)

_FLOAT, _UINT, _USHORT, _UBYTE, _SHORT, _BYTE = 5126, 5125, 5123, 5121, 5122, 5120
_ARRAY, _ELEMENTS = 34962, 34963
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}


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


def write_glb(path: os.PathLike | str, export: CharacterExport) -> Path:
    """Write ``export`` as a binary glTF 2.0 file (:func:`glb_bytes`), atomically; return the path."""
    data = glb_bytes(export)
    path = Path(path)
    atomic_write_bytes(path, data)
    logger.info("wrote %s (%d bytes)", path, len(data))
    return path


def glb_bytes(export: CharacterExport) -> bytes:
    """The GLB file of a character, as bytes (the same export gives the same bytes).

    Layout: the face mesh (``<name>_face`` node) with NORMAL (recomputed where missing or not
    unit), TEXCOORD_0 (v flipped for glTF) and, with a normal map, TANGENT (:func:`vertex_tangents`
    in export space); its morph targets named in ``mesh.extras.targetNames`` and the primitive's
    extras, sparse accessors where that is smaller; the strands as a mesh ``hair`` with one
    ``LINES`` primitive (a segment between consecutive points of each strand), ``_WIDTH`` (metres,
    per point), ``_REGION`` (float label, per point), ``COLOR_0`` when the strands have colours,
    and the same target names, so that viewers drive skin and hair with one weight; each extra
    mesh as a mesh and node of its name; the animation as node weights and root motion.

    Parameters
    ----------
    export : CharacterExport
        Everything but the USD material's files is written.

    Returns
    -------
    bytes
    """
    tf = export.transform
    storage = (export.sparse_tolerance, export.sparse, export.morph_normals)
    b = _Builder()
    gltf = g.GLTF2(asset=g.Asset(generator=f"lifelike {__version__}", version="2.0"))
    if export.mesh.uv is None and (export.base_color is not None or export.normal_map is not None):
        raise ValueError("textures need texture coordinates: the mesh has no uv")
    skin = _material(gltf, b, export.base_color, export.normal_map)
    names = _add_surface(gltf, b, export.name, export.mesh, export.targets(), tf, skin, export.normal_map is not None,
                         storage)
    gltf.nodes[-1].name = f"{export.name}_face"
    animated = [(0, names)]
    if export.strands is not None and export.strands.n_strands:
        hair_names = _add_hair(gltf, b, export.strands, export.strand_targets(), names, tf, export.hair_color, storage)
        animated.append((len(gltf.nodes) - 1, hair_names))
    animated += _add_extra_meshes(gltf, b, export, skin, storage)
    gltf.nodes.append(g.Node(name=export.name, children=list(range(len(gltf.nodes)))))
    gltf.scenes.append(g.Scene(name=export.name, nodes=[len(gltf.nodes) - 1], extras=jsonable(dict(export.extras))))
    gltf.scene = 0
    if export.animation is not None:
        _add_animation(gltf, b, export.animation, animated)
        _add_root_motion(gltf, b, export.animation, len(gltf.nodes) - 1)
    return _container(gltf, b)


def _add_extra_meshes(gltf, b: _Builder, export: CharacterExport, skin: int, storage) -> list[tuple[int, list[str]]]:
    """The export's extra meshes; ``(node, target names)`` of each."""
    animated, flat_skin = [], None
    for extra in export.extra_meshes:
        if extra.mesh.uv is not None and export.base_color is not None:
            # The photo texture without the normal map: an extra mesh (the viewer's "coarse") must
            # not borrow the main surface's detail, and a normal map would need its own tangents.
            if flat_skin is None:
                flat_skin = skin if export.normal_map is None else _flat_skin_material(gltf, skin)
            material = flat_skin
        else:
            material = _plain_material(gltf, extra.name, (0.75, 0.6, 0.5))
        targets = {} if extra.deltas is None else {n: extra.deltas[k] for k, n in enumerate(export.names)}
        part_names = _add_surface(gltf, b, extra.name, extra.mesh, targets, export.transform, material, False, storage)
        animated.append((len(gltf.nodes) - 1, part_names))
    return animated


def _container(gltf, b: _Builder) -> bytes:
    """The GLB container of the JSON model and the binary chunk (laid out here: pygltflib would
    copy the binary chunk twice more)."""
    gltf.buffers.append(g.Buffer(byteLength=b.size))
    gltf.bufferViews = b.views
    gltf.accessors = b.accessors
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
    shading = None if surface is None else NormalDeltas(*surface)
    for key, delta in deltas.items():
        d = np.asarray(delta, np.float64)
        if d.shape != (n, 3) or not np.all(np.isfinite(d)):
            raise ValueError(f"morph target {key!r} must be finite ({n}, 3), got {d.shape}")
        d = d if tf is None else tf.apply_offsets(d)
        target = g.Attributes(POSITION=b.delta(d, tolerance, key, sparse))
        if shading is not None:
            target.NORMAL = b.delta(shading(d, tolerance), 1e-6, f"{key}_normal", sparse)
        primitive.targets.append(target)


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
    check_strands(strands)
    points = np.asarray(strands.points, np.float64)
    counts = np.asarray(strands.counts, np.int64)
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
