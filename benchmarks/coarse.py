"""Benchmark of the foundation stages: load, landmarks, dense mesh, lighting, export.

For every shared photo and the astronaut, at native size and upscaled 2x and 4x: median seconds
per stage over ``--repeats`` runs, the vertex count, and the depth error of the reconstruction on
renders of random ICT-FaceKit faces. Target: under 1.5 s for a 1000x1000 photo at stride 1.

    python benchmarks/coarse.py [--json PATH] [--repeats 3] [--scales 1 2 4] [--ict 5]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ICT_NPZ, median, print_table, shared_photos, upscale, write_json  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", help="also write the results here")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scales", type=float, nargs="+", default=[1, 2, 4])
    parser.add_argument("--ict", type=int, default=5, help="random ICT faces for the depth error")
    args = parser.parse_args(argv)

    from lifelike.io.images import photo_from_array
    from lifelike.pipeline import ReconstructOptions, reconstruct

    rows, records = [], []
    stages = ("load", "landmarks", "dense_mesh", "lighting", "export")
    for name, pixels in shared_photos().items():
        for scale in args.scales:
            image = upscale(pixels, scale)
            runs = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                photo = photo_from_array(image, path=name)  # decode cost measured separately below
                load = time.perf_counter() - start
                # The foundation stages only; stride 1 at native size (the target's setting), the
                # vertex budget above that.
                options = ReconstructOptions(stride=1 if scale == 1 else None, wrinkles=False, hair=False, head=False,
                                             expressions=None)
                character = reconstruct(photo, options)
                seconds = dict(character.seconds)
                seconds["dense_mesh"] += seconds.pop("mesh", 0.0)
                seconds["export"] = _export_seconds(character)
                seconds["load"] = load + _decode_seconds(image)
                runs.append(seconds)
            med = {s: median(r[s] for r in runs) for s in stages}
            total = sum(med.values())
            record = {"photo": name, "scale": scale, "width": image.shape[1], "height": image.shape[0],
                      "stride": character.stride, "vertices": character.mesh.n_vertices,
                      "seconds": med, "total_seconds": total}
            records.append(record)
            rows.append([name, f"{image.shape[1]}x{image.shape[0]}", character.stride, character.mesh.n_vertices,
                         *[med[s] for s in stages], total])
    print_table("Foundation stages (median seconds)", ["photo", "size", "stride", "vertices", *stages, "total"], rows)

    depth = []
    if ICT_NPZ.exists() and args.ict > 0:
        from lifelike.testing.faces import depth_error_on_ict, load_ict

        model = load_ict(ICT_NPZ)
        rng = np.random.default_rng(0)
        depth = [depth_error_on_ict(model, rng) for _ in range(args.ict)]
        print_table("Depth error on ICT renders (after similarity alignment)",
                    ["faces", "median % of face size", "max %"],
                    [[len(depth), 100 * median(depth), 100 * max(depth)]])
    native = [r["total_seconds"] for r in records if r["scale"] == 1 and r["width"] == 1000]
    if native:
        print(f"\n1000x1000 at stride 1: median total {median(native):.2f} s (target < 1.5 s)")
    write_json(args.json, {"benchmark": "coarse", "runs": records, "ict_depth_error": depth})
    return 0


def _export_seconds(character) -> float:
    """The foundation's exports: character.glb (photo texture), character.obj (+ MTL, texture)
    and result.json, into a temporary folder."""
    from lifelike.io.gltf import GltfTexture, write_glb
    from lifelike.io.scene import CharacterExport
    from lifelike.io.obj import write_obj
    from lifelike.io.units import export_transform
    from lifelike.outputs import result_document, write_json
    from lifelike.pictures import to_uint8

    folder = Path(tempfile.mkdtemp())
    start = time.perf_counter()
    transform = export_transform(character.landmarks)
    photo = to_uint8(character.photo.pixels)
    write_glb(folder / "character.glb", CharacterExport(character.mesh, transform=transform,
                                                        base_color=GltfTexture(image=photo, name="photo", mime_type="image/jpeg")))
    write_obj(folder / "character.obj", character.mesh, texture_image=photo, transform=transform)
    write_json(folder / "result.json", result_document(character, {}))
    elapsed = time.perf_counter() - start
    shutil.rmtree(folder)
    return elapsed


def _decode_seconds(image: np.ndarray) -> float:
    """Time to decode this image from a JPEG file (the load stage of a real run)."""
    import cv2

    from lifelike.io.images import load_photo

    folder = Path(tempfile.mkdtemp())
    path = folder / "photo.jpg"
    cv2.imwrite(str(path), (np.clip(image, 0, 1) * 255).astype(np.uint8)[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    start = time.perf_counter()
    load_photo(path)
    elapsed = time.perf_counter() - start
    shutil.rmtree(folder)
    return elapsed


if __name__ == "__main__":
    raise SystemExit(main())
