"""The glTF 2.0 reader (``.glb`` binary and ``.gltf`` JSON): mesh, morph targets, strands, animation.

The reader works on the parsed JSON itself (plain dicts): decoding it into pygltflib's dataclasses
costs a second for a 60-target rig, and a malformed file then fails in less predictable ways.
"""

from __future__ import annotations

import base64
import json
import os
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from lifelike.errors import LifelikeError, MeshInputError, TemplateError
from lifelike.io._validate import existing_file, read_bytes, validate_mesh
from lifelike.io.scene import MorphAnimation, Scene
from lifelike.types import Mesh, Strands
from lifelike.vectors import unit_rows

__all__ = ["read_glb"]

_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_UNSUPPORTED = ("KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression")
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def read_glb(path: os.PathLike | str, *, require_targets: bool = False, drop_degenerate: bool = False) -> Scene:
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
    Scene

    Raises
    ------
    InputFileError
        Missing or unreadable file.
    MeshInputError
        Not glTF, truncated, inconsistent accessors, no triangle mesh, invalid geometry.
    TemplateError
        ``require_targets`` and the mesh has no morph targets.
    """
    path = existing_file(path)
    data = read_bytes(path)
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


def _gltf_scene(gltf: dict, blob, path: Path, drop_degenerate: bool) -> Scene:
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
    return Scene(mesh, targets, strands, strand_targets, animation, extras, images)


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

