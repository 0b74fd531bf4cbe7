"""Write the seed inputs of the fuzz corpus (small valid files of every format we read).

    python fuzz/make_seed_corpus.py [tests/data/fuzz-corpus]

Each file's first byte selects the harness target (see ``fuzz_loaders.TARGETS``).
"""

from __future__ import annotations

import io
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

TARGETS = (".png", ".jpg", ".tif", ".webp", ".obj", ".ply", ".glb", "template.glb")


def _image(fmt: str, mode: str = "RGB") -> bytes:
    rng = np.random.default_rng(len(fmt) + len(mode))
    pixels = (rng.random((32, 32, 3)) * 255).astype(np.uint8)
    image = Image.fromarray(pixels).convert(mode)
    buffer = io.BytesIO()
    image.save(buffer, fmt)
    return buffer.getvalue()


def _mesh_files(folder: Path) -> dict[str, bytes]:
    from lifelike.io.gltf import glb_bytes
    from lifelike.io.scene import CharacterExport, MorphTargets
    from lifelike.io.obj import write_obj
    from lifelike.io.ply import write_ply
    from lifelike.types import Mesh

    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.2]], float)
    triangles = np.array([[0, 1, 2], [1, 3, 2]])
    mesh = Mesh(vertices, triangles, uv=vertices[:, :2].copy())
    write_obj(folder / "m.obj", mesh)
    write_ply(folder / "m.ply", mesh)
    return {
        ".obj": (folder / "m.obj").read_bytes(),
        ".ply": (folder / "m.ply").read_bytes(),
        ".glb": glb_bytes(CharacterExport(mesh)),
        "template.glb": glb_bytes(CharacterExport(mesh, rig=MorphTargets.of({"smile": np.full((4, 3), 0.1)}))),
    }


def main(argv=None) -> int:
    out = Path((argv or sys.argv[1:] or ["tests/data/fuzz-corpus"])[0])
    out.mkdir(parents=True, exist_ok=True)
    seeds = {
        ".png": [_image("PNG"), _image("PNG", "P"), _image("PNG", "LA")],
        ".jpg": [_image("JPEG"), _image("JPEG", "CMYK"), _image("JPEG", "L")],
        ".tif": [_image("TIFF"), _image("TIFF", "I;16")],
        ".webp": [_image("WEBP")],
    }
    with tempfile.TemporaryDirectory() as tmp:
        for target, data in _mesh_files(Path(tmp)).items():
            seeds[target] = [data]
    count = 0
    for target, items in seeds.items():
        for k, data in enumerate(items):
            name = f"seed-{target.strip('.').replace('.', '-')}-{k}"
            (out / name).write_bytes(bytes([TARGETS.index(target)]) + data)
            count += 1
    print(f"wrote {count} seed inputs to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
