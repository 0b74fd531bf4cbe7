"""A small synthetic character (dome face, named blendshapes, a moustache following the smile) as GLB."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib as g
import pytest

from lifelike.io.gltf import GltfTexture, write_glb
from lifelike.io.scene import CharacterExport, MorphTargets
from lifelike.io.units import ExportTransform
from lifelike.types import Mesh, Strands

#: Image-space size of the synthetic face (pixels) and the export scale (metres per pixel).
SIZE, SCALE = 400.0, 0.0005
TRANSFORM = ExportTransform(scale=SCALE, origin=np.array([SIZE / 2, SIZE / 2, 0.0]))
TARGETS = ("smile", "jawOpen", "mouthFunnel", "browInnerUp")


@dataclass(frozen=True)
class Character:
    """What the synthetic GLB holds, in export space (metres, Y up)."""

    path: Path
    names: tuple[str, ...]
    strand_points: np.ndarray  # (P, 3) export space
    strand_deltas: dict  # name -> (P, 3) export space
    n_vertices: int


def _grid(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs = np.linspace(0.0, SIZE, n)
    x, y = np.meshgrid(xs, xs)
    r2 = ((x - SIZE / 2) ** 2 + (y - SIZE / 2) ** 2) / (SIZE / 2) ** 2
    z = -120.0 * np.sqrt(np.clip(1.2 - r2, 0.05, None))  # a dome toward the camera (z < 0 is nearer)
    z += 2.5 * np.sin(y / 6.0) * np.exp(-((y - 90) / 30) ** 2)  # forehead furrows the light can rake
    vertices = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    # counter-clockwise as displayed with y down: normals toward the camera (types.Mesh)
    triangles = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    uv = np.column_stack([x.ravel() / SIZE, 1.0 - y.ravel() / SIZE])
    return vertices, triangles, uv


def _blob(points: np.ndarray, centre, sigma: float) -> np.ndarray:
    return np.exp(-np.sum((points[:, :2] - np.asarray(centre)) ** 2, axis=1) / (2 * sigma**2))


def _targets(vertices: np.ndarray) -> dict[str, np.ndarray]:
    """Image-space deltas (pixels): the mouth corners up and out, the jaw down, the brows up."""
    left, right = _blob(vertices, (140, 300), 28), _blob(vertices, (260, 300), 28)
    smile = np.zeros_like(vertices)
    smile[:, 0] = 14 * (right - left)
    smile[:, 1] = -22 * (left + right)
    jaw = np.zeros_like(vertices)
    jaw[:, 1] = 30 * np.clip((vertices[:, 1] - 290) / 110, 0, 1)
    funnel = np.zeros_like(vertices)
    funnel[:, 2] = -18 * _blob(vertices, (200, 310), 25)
    brow = np.zeros_like(vertices)
    brow[:, 1] = -12 * _blob(vertices, (200, 120), 40)
    return dict(zip(TARGETS, (smile, jaw, funnel, brow)))


def _moustache(vertices: np.ndarray, triangles: np.ndarray, rng: np.random.Generator):
    """Strands rooted on triangles above the upper lip; each point moves with its root (Eq. 5.1, rigidly)."""
    centroids = vertices[triangles].mean(axis=1)
    near = np.flatnonzero((np.abs(centroids[:, 0] - 200) < 75) & (np.abs(centroids[:, 1] - 282) < 12))
    chosen = rng.choice(near, size=min(90, len(near)), replace=False)
    bary = rng.dirichlet(np.ones(3), size=len(chosen))
    roots = np.einsum("sk,skd->sd", bary, vertices[triangles[chosen]])
    k = 8
    t = np.linspace(0.0, 1.0, k)
    side = np.sign(roots[:, 0] - 200)[:, None]
    points = np.stack([roots[:, None, 0] + side * 10 * t, roots[:, None, 1] + 26 * t, roots[:, None, 2] - 14 * t + 10 * t**2], axis=-1)
    widths = np.tile(3.0 * (1.0 - t), len(chosen))
    strands = Strands(points=points.reshape(-1, 3), counts=np.full(len(chosen), k), widths=widths,
                      region=np.zeros(len(chosen), np.int64), root_triangle=chosen, root_barycentric=bary)
    return strands, chosen, bary, k


def _add_coarse_mesh(path: Path, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """Append a second triangle mesh named "coarse" (as the pipeline may write) to the GLB."""
    gltf = g.GLTF2.load(str(path))
    for accessor in gltf.accessors:  # pygltflib reads an absent byteOffset as 0; keep it absent
        if accessor.bufferView is None:
            accessor.byteOffset = None
    blob = gltf.binary_blob()
    pos = TRANSFORM.apply(vertices).astype(np.float32)
    data = [pos.tobytes(), triangles.astype(np.uint16).tobytes()]
    offset = len(blob)
    views = []
    for chunk, target in zip(data, (34962, 34963)):
        views.append(g.BufferView(buffer=0, byteOffset=offset, byteLength=len(chunk), target=target))
        offset += len(chunk) + (-len(chunk) % 4)
    blob += b"".join(c + b"\0" * (-len(c) % 4) for c in data)
    base = len(gltf.bufferViews)
    gltf.bufferViews += views
    gltf.accessors += [
        g.Accessor(bufferView=base, componentType=5126, count=len(pos), type="VEC3",
                   min=pos.min(0).tolist(), max=pos.max(0).tolist()),
        g.Accessor(bufferView=base + 1, componentType=5123, count=triangles.size, type="SCALAR"),
    ]
    gltf.meshes.append(g.Mesh(name="coarse", primitives=[g.Primitive(attributes=g.Attributes(POSITION=len(gltf.accessors) - 2),
                                                                      indices=len(gltf.accessors) - 1, material=len(gltf.materials))]))
    gltf.materials.append(g.Material(name="coarse", pbrMetallicRoughness=g.PbrMetallicRoughness(
        baseColorFactor=[0.75, 0.6, 0.5, 1.0], metallicFactor=0.0, roughnessFactor=0.7)))
    gltf.nodes.append(g.Node(name="coarse", mesh=len(gltf.meshes) - 1))
    root = gltf.scenes[0].nodes[0]
    gltf.nodes[root].children.append(len(gltf.nodes) - 1)
    gltf.buffers[0].byteLength = len(blob)
    gltf.set_binary_blob(blob)
    gltf.save_binary(str(path))


def make_character(folder: Path, *, coarse: bool = True, hair: bool = True) -> Character:
    """Write ``folder/character.glb`` and return what it holds."""
    rng = np.random.default_rng(7)
    folder.mkdir(parents=True, exist_ok=True)
    vertices, triangles, uv = _grid(61)
    deltas = _targets(vertices)
    yy, xx = np.mgrid[0:128, 0:128] / 128.0
    skin = np.stack([0.85 - 0.1 * yy, 0.65 - 0.05 * xx, 0.55 + 0.0 * xx], axis=-1)
    options = dict(transform=TRANSFORM, rig=MorphTargets.of(deltas), base_color=GltfTexture(image=skin, name="photo"))
    strand_points, strand_deltas = np.zeros((0, 3)), {}
    if hair:
        strands, tri, bary, k = _moustache(vertices, triangles, rng)
        root_delta = {n: np.einsum("sk,skd->sd", bary, d[triangles[tri]]) for n, d in deltas.items()}
        image_deltas = {n: np.repeat(d, k, axis=0) for n, d in root_delta.items()}
        options.update(strands=strands, strand_deltas=np.stack([image_deltas[n] for n in deltas]))
        strand_points = TRANSFORM.apply(strands.points)
        strand_deltas = {n: TRANSFORM.apply_offsets(d) for n, d in image_deltas.items()}
    path = write_glb(folder / "character.glb", CharacterExport(Mesh(vertices=vertices, triangles=triangles, uv=uv), **options))
    if coarse:
        cv, ct, _ = _grid(11)
        _add_coarse_mesh(path, cv, ct)
    return Character(path=path, names=TARGETS, strand_points=strand_points, strand_deltas=strand_deltas,
                     n_vertices=len(vertices))


@pytest.fixture(scope="session")
def character(tmp_path_factory) -> Character:
    return make_character(tmp_path_factory.mktemp("viewer") / "out")
