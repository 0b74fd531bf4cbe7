"""Benchmark of the file writers: seconds and sizes of every export format.

Two meshes: a 1000 x 1000 pixel-aligned grid (1M vertices, 2M triangles, normals and UVs), and a
50k-vertex face with 60 expression blendshapes (each moving a smooth patch of 3-15 % of the
vertices, like a transferred ARKit shape) plus 2000 hair strands with the same 60 targets. For each
writer: median seconds over ``--repeats`` runs and the file size; for the rig, sparse against
dense morph-target storage. Target: OBJ of the 1M-vertex mesh in under 1 s.

    python benchmarks/export.py [--json PATH] [--repeats 3] [--grid 1000] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median, print_table, write_json  # noqa: E402

from lifelike.io.gltf import GltfTexture, read_glb, write_glb  # noqa: E402
from lifelike.io.obj import read_obj  # noqa: E402
from lifelike.io.obj import write_obj  # noqa: E402
from lifelike.io.ply import write_ply  # noqa: E402
from lifelike.io.scene import CharacterExport, MorphAnimation, MorphTargets  # noqa: E402
from lifelike.io.units import ExportTransform  # noqa: E402
from lifelike.io.usd import write_usd  # noqa: E402
from lifelike.types import Mesh, Strands  # noqa: E402


def grid(side: int) -> Mesh:
    """A pixel-aligned grid of ``side`` x ``side`` vertices over a smooth bump (image space)."""
    yy, xx = np.mgrid[0:side, 0:side].astype(np.float64)
    r2 = ((xx - side / 2) ** 2 + (yy - side / 2) ** 2) / (side / 2.5) ** 2
    z = -0.3 * side * np.exp(-r2)
    idx = np.arange(side * side).reshape(side, side)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    gy, gx = np.gradient(z)
    normals = np.column_stack([gx.ravel(), gy.ravel(), -np.ones(side * side)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    uv = np.column_stack([xx.ravel() / (side - 1), 1 - yy.ravel() / (side - 1)])
    return Mesh(np.column_stack([xx.ravel(), yy.ravel(), z.ravel()]), triangles, normals, uv, idx.reshape(-1, 1).repeat(2, 1))


def expression_deltas(mesh: Mesh, k: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """``k`` smooth local deltas (exactly 0 outside a disc holding 3-15 % of the vertices)."""
    xy = mesh.vertices[:, :2]
    span = np.ptp(xy, axis=0).max()
    out = {}
    for i in range(k):
        centre = xy[rng.integers(len(xy))]
        radius = span * np.sqrt(rng.uniform(0.03, 0.15) / np.pi)
        falloff = np.clip(1 - np.sum((xy - centre) ** 2, axis=1) / radius**2, 0, None) ** 2
        out[f"shape_{i:02d}"] = falloff[:, None] * rng.normal(scale=span * 0.02, size=3)
    return out


def hair(rng: np.random.Generator, n: int, span: float) -> Strands:
    counts = rng.integers(6, 16, n)
    roots = rng.uniform(0.2 * span, 0.8 * span, size=(n, 3))
    points = np.concatenate([r + np.cumsum(rng.normal(scale=span * 0.004, size=(c, 3)), axis=0) for r, c in zip(roots, counts)])
    widths = np.concatenate([np.linspace(0.3, 0.0, c) for c in counts])
    return Strands(points, counts.astype(np.int64), widths, rng.integers(0, 4, n))


def textures(mesh: Mesh, side: int) -> tuple[np.ndarray, np.ndarray]:
    """A photo-like texture (scikit-image's astronaut at ``side`` px) and the grid's normal map."""
    import cv2
    import skimage.data

    photo = cv2.resize(skimage.data.astronaut(), (side, side), interpolation=cv2.INTER_CUBIC)
    n = mesh.normals.reshape(side, side, 3) * [1, -1, -1]  # tangent space of a frontal grid
    return photo, np.clip(np.rint((n + 1) * 127.5), 0, 255).astype(np.uint8)


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and CPU seconds of ``fn`` (CPU time is what the code costs on a shared machine)."""
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return median(wall), median(cpu)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", help="also write the results here")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--grid", type=int, default=1000, help="side of the big grid (1000 = 1M vertices)")
    parser.add_argument("--rig-side", type=int, default=224, help="side of the rig grid (224 = 50k vertices)")
    parser.add_argument("--targets", type=int, default=60)
    parser.add_argument("--quick", action="store_true", help="a 300 x 300 grid, one repeat")
    args = parser.parse_args(argv)
    if args.quick:
        args.grid, args.repeats = 300, 1
    from pxr import Usd  # noqa: F401  (imported before timing: usd-core's start-up is not a write)

    rng = np.random.default_rng(0)
    folder = Path(tempfile.mkdtemp(prefix="lifelike-export-bench-"))
    tf = ExportTransform(scale=0.063 / (0.3 * args.grid), origin=np.array([args.grid / 2, args.grid / 2, 0.0]))

    big = grid(args.grid)
    photo, normal_map = textures(big, args.grid)
    writers = {
        "OBJ": (folder / "big.obj", lambda p: write_obj(p, big, transform=tf)),
        "PLY (+2 attributes)": (folder / "big.ply", lambda p: write_ply(p, big, transform=tf, vertex_attributes={"displacement": big.vertices[:, 2], "region": np.arange(big.n_vertices) % 5})),
        "GLB": (folder / "big.glb", lambda p: write_glb(p, CharacterExport(big, transform=tf))),
        "GLB + photo and normal map (PNG, level 1)": (folder / "big_tex.glb", lambda p: write_glb(p, CharacterExport(big, transform=tf, base_color=GltfTexture(photo, "photo"), normal_map=GltfTexture(normal_map, "normal")))),
        "USD (usdc)": (folder / "big.usdc", lambda p: write_usd(p, CharacterExport(big, transform=tf))),
        "USD (usda text)": (folder / "big.usda", lambda p: write_usd(p, CharacterExport(big, transform=tf))),
    }
    big_rows, big_records = [], []
    for label, (path, write) in writers.items():
        seconds, cpu = timed(lambda: write(path), args.repeats)
        size = path.stat().st_size
        big_rows.append([label, big.n_vertices, big.n_triangles, seconds, cpu, size / 2**20])
        big_records.append({"format": label, "vertices": big.n_vertices, "triangles": big.n_triangles, "seconds": seconds, "cpu_seconds": cpu, "bytes": size})
    seconds, cpu = timed(lambda: read_obj(folder / "big.obj"), args.repeats)
    big_rows.append(["read OBJ back (read_obj)", big.n_vertices, big.n_triangles, seconds, cpu, (folder / "big.obj").stat().st_size / 2**20])
    big_records.append({"format": "read OBJ", "seconds": seconds, "cpu_seconds": cpu})
    columns = ["format", "vertices", "triangles", "seconds", "CPU s", "MiB"]
    print_table(f"{args.grid} x {args.grid} grid: write seconds (median of {args.repeats}) and size", columns, big_rows)

    face = grid(args.rig_side)
    deltas = expression_deltas(face, args.targets, rng)
    moving = np.mean([np.mean(np.linalg.norm(d, axis=1) > 0) for d in deltas.values()])
    strands = hair(rng, 2000, args.rig_side)
    strand_deltas = {k: rng.normal(scale=0.5, size=strands.points.shape) * (i % 2) for i, k in enumerate(deltas)}
    animation = MorphAnimation(np.linspace(0, 2, 49), rng.uniform(size=(49, 3)), tuple(list(deltas)[:3]))
    rig = CharacterExport(face, transform=tf, rig=MorphTargets.of(deltas), strands=strands,
                          strand_deltas=np.stack(list(strand_deltas.values())), animation=animation)
    dense = replace(rig, sparse=False)
    rig_rows, rig_records = [], []
    rig_writers = {
        "GLB sparse": (folder / "rig.glb", lambda p: write_glb(p, rig)),
        "GLB dense": (folder / "rig_dense.glb", lambda p: write_glb(p, dense)),
        "GLB sparse + morph normals": (folder / "rig_normals.glb", lambda p: write_glb(p, replace(rig, morph_normals=True))),
        "USD (usdc) sparse": (folder / "rig.usdc", lambda p: write_usd(p, rig)),
        "USD (usdc) dense": (folder / "rig_dense.usdc", lambda p: write_usd(p, dense)),
        "USD (usda) sparse": (folder / "rig.usda", lambda p: write_usd(p, rig)),
        "OBJ, one per expression": (folder / "rig_shape_00.obj", lambda p: [write_obj(folder / f"rig_{k}.obj", Mesh(face.vertices + d, face.triangles, None, face.uv), transform=tf) for k, d in deltas.items()]),
    }
    for label, (path, write) in rig_writers.items():
        seconds, cpu = timed(lambda: write(path), args.repeats)
        size = path.stat().st_size if "per expression" not in label else sum(p.stat().st_size for p in folder.glob("rig_shape_*.obj"))
        rig_rows.append([label, face.n_vertices, len(deltas), seconds, cpu, size / 2**20])
        rig_records.append({"format": label, "vertices": face.n_vertices, "targets": len(deltas), "seconds": seconds, "cpu_seconds": cpu, "bytes": size})
    seconds, cpu = timed(lambda: read_glb(folder / "rig.glb"), args.repeats)
    rig_rows.append(["read GLB back (read_glb)", face.n_vertices, len(deltas), seconds, cpu, (folder / "rig.glb").stat().st_size / 2**20])
    rig_records.append({"format": "read GLB", "seconds": seconds, "cpu_seconds": cpu})
    print_table(
        f"{face.n_vertices}-vertex rig, {len(deltas)} blendshapes (each moves {100 * moving:.1f} % of the vertices on average) "
        f"+ {strands.n_strands} strands with their targets: write seconds and size",
        ["format", "vertices", "targets", "seconds", "CPU s", "MiB"],
        rig_rows,
    )
    sizes = {r["format"]: r["bytes"] for r in rig_records if "bytes" in r}
    print(f"\nsparse / dense size: GLB {sizes['GLB sparse'] / sizes['GLB dense']:.3f}, USD {sizes['USD (usdc) sparse'] / sizes['USD (usdc) dense']:.3f}")
    for path in folder.iterdir():
        path.unlink()
    folder.rmdir()
    write_json(args.json, {"benchmark": "export", "repeats": args.repeats, "grid": big_records, "rig": rig_records,
                           "mean_moving_fraction": float(moving), "target_obj_1m_seconds": 1.0})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
