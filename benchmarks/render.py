"""Rasteriser speed/memory and lighting-fit accuracy.

Usage::

    python benchmarks/render.py [--json PATH] [--quick] [--seeds N] [--raycast-python PY]

Tables:

1. ``rasterize`` and ``render_normals`` on the ICT-FaceKit neutral head (52k triangles) at
   1, 4 and 16 MP and on a 1M-vertex grid mesh (2M triangles) at 1 MP: median seconds and the
   peak resident memory of a fresh process running that case.
2. The same ICT renders by Embree ray casting (trimesh + embreex, first hit only), when an
   interpreter with ``embreex`` is given by ``--raycast-python`` or is this one.
3. ``fit_lighting`` on textured renders of a sphere and of random ICT identities under random
   lights (ambient + one distant light, and ambient + two lights), clean and with 5 % of the
   face painted with highlights and hair: coefficient error ``||l - l_true|| / ||l_true||``
   after the albedo-mean normalisation, shading error over the fitted pixels, seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from _common import ICT_NPZ as ICT  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)


def _frame(points, size, fill=0.8):
    """Y-up model -> image space filling ``fill`` of a square image (no lifelike import)."""
    p = points * np.array([1.0, -1.0, -1.0])
    lo, hi = p.min(0), p.max(0)
    s = fill * size / max(hi[:2] - lo[:2])
    out = p * s
    out[:, :2] += (size - 1) / 2.0 - s * (lo[:2] + hi[:2]) / 2.0
    out[:, 2] -= out[:, 2].min()
    return out


def _grid_mesh(n):
    j, i = np.mgrid[0:n, 0:n]
    v = np.c_[i.ravel() * 0.999 + 0.3, j.ravel() * 0.999 + 0.3, 10 * np.sin(i.ravel() / 50.0)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _case_mesh(case):
    kind, size = case.split(":")
    size = int(size)
    if kind == "grid":
        v, t = _grid_mesh(1000)
        return v, t, size
    with np.load(ICT) as data:
        return _frame(data["neutral"].astype(np.float64), size), data["triangles"].astype(np.int64), size


def child_raster(case, repeats):
    from lifelike.render import rasterize, render_normals

    v, t, size = _case_mesh(case)
    times, cpu, normal_times = [], [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        frags = rasterize(v, t, size, size)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
        del frags
    start = time.perf_counter()
    frags, _ = render_normals(v, t, size, size)
    normal_times.append(time.perf_counter() - start)
    return {
        "case": case, "triangles": int(len(t)), "pixels": size * size, "covered": int(frags.mask.sum()),
        "seconds": float(np.median(times)), "cpu_seconds": float(np.median(cpu)), "normals_seconds": float(np.median(normal_times)),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def child_raycast(case, repeats):
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    v, t, size = _case_mesh(case)
    rmi = RayMeshIntersector(trimesh.Trimesh(v, t, process=False))
    yy, xx = np.mgrid[0:size, 0:size]
    origins = np.stack([xx.ravel(), yy.ravel(), np.full(size * size, -10.0)], 1).astype(np.float64)
    directions = np.tile([0.0, 0.0, 1.0], (size * size, 1))
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        hit = rmi.intersects_first(origins, directions)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {
        "case": case, "covered": int((hit >= 0).sum()), "seconds": float(np.median(times)),
        "cpu_seconds": float(np.median(cpu)),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _run_child(python, mode, case, repeats):
    cmd = [python, str(Path(__file__).resolve()), "--child", mode, case, str(repeats)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        return {"case": case, "error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def lighting_table(seeds, quick):
    sys.path.insert(0, str(ROOT / "tests"))
    from test_lighting import coefficient_error, corrupt, face_scene, random_light, sphere_scene  # noqa: E402

    from lifelike.lighting import fit_lighting
    from lifelike.render.sh import directional_light, sh_basis
    from lifelike.testing.faces import load_ict, render_face
    from lifelike.types import Mesh

    model = load_ict(ICT) if ICT.exists() else None

    def two_lights(rng):
        d = rng.normal(size=3)
        d[2] = -abs(d[2])
        return 0.7 * random_light(rng) + directional_light(d, colour=rng.uniform(0.2, 0.4, 3))

    rows = []
    for scene in ("sphere", "face"):
        if scene == "face" and model is None:
            continue
        for family in ("one light", "two lights"):
            for damaged in (False, True):
                errs, shade_errs, secs, iters = [], [], [], []
                for seed in range(seeds):
                    rng = np.random.default_rng(1000 + seed)
                    r, mask = sphere_scene(400, rng) if scene == "sphere" else face_scene(model, 300, rng)
                    if family == "two lights":  # re-render the same mesh and albedo under two lights
                        l2 = two_lights(rng)
                        r = render_face(Mesh(r.mesh.vertices, r.mesh.triangles), r.image.shape[1], r.image.shape[0], l2, r.albedo)
                    image = corrupt(r, mask, rng)[0] if damaged else r.image
                    start = time.perf_counter()
                    lt = fit_lighting(image, r.normals, mask)
                    secs.append(time.perf_counter() - start)
                    iters.append(lt.iterations)
                    errs.append(coefficient_error(lt, r.coefficients, r.albedo[mask].mean(0)))
                    Y = sh_basis(r.normals[mask])
                    l_est = lt.coefficients * (lt.skin_albedo / r.albedo[mask].mean(0))[:, None]
                    s_est, s_true = Y @ l_est.T, Y @ r.coefficients.T
                    shade_errs.append(float(np.linalg.norm(s_est - s_true) / np.linalg.norm(s_true)))
                rows.append({
                    "scene": scene, "light": family, "corrupted_5pct": damaged, "seeds": seeds,
                    "coef_err_median": float(np.median(errs)), "coef_err_max": float(np.max(errs)),
                    "shading_err_median": float(np.median(shade_errs)), "seconds_median": float(np.median(secs)),
                    "iterations_median": float(np.median(iters)), "pixels": int(mask.sum()),
                })
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="1 repeat, 2 lighting seeds")
    parser.add_argument("--seeds", type=int, default=None, help="lighting seeds per row (default 4)")
    parser.add_argument("--raycast-python", default=sys.executable, help="interpreter with trimesh + embreex")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        mode, case, repeats = args.child
        fn = child_raster if mode == "raster" else child_raycast
        print(json.dumps(fn(case, int(repeats))))
        return
    if not ICT.exists():
        print(f"ICT-FaceKit model not found at {ICT}: only the grid-mesh case runs", file=sys.stderr)
    repeats = 1 if args.quick else 3
    seeds = args.seeds or (2 if args.quick else 4)
    cases = ([f"ict:{s}" for s in (1000, 2000, 4000)] if ICT.exists() else []) + ["grid:1000"]
    results = {"raster": [], "raycast": [], "lighting": []}
    results["load_average_1min"] = os.getloadavg()[0]
    print(f"load average {results['load_average_1min']:.1f} on {os.cpu_count()} cores (wall times stretch with it; CPU times less)")
    print(f"{'case':<11} {'triangles':>9} {'MP':>5} {'covered':>9} {'rasterize s':>11} {'cpu s':>6} {'+normals s':>10} {'peak MB':>8}")
    for case in cases:
        r = _run_child(sys.executable, "raster", case, repeats if not case.endswith("4000") else 1)
        results["raster"].append(r)
        if "error" in r:
            print(f"{case:<11} error: {r['error']}")
            continue
        print(f"{case:<11} {r['triangles']:>9} {r['pixels'] / 1e6:>5.0f} {r['covered']:>9} {r['seconds']:>11.3f} {r['cpu_seconds']:>6.3f} "
              f"{r['normals_seconds']:>10.3f} {r['peak_rss_mb']:>8.0f}")
    print(f"\nEmbree ray casting (trimesh+embreex via {args.raycast_python}), first hit only")
    for case in [c for c in cases if c.startswith("ict")]:
        r = _run_child(args.raycast_python, "raycast", case, 1)
        results["raycast"].append(r)
        if "error" in r:
            print(f"{case:<11} unavailable: {r['error']}")
            break
        print(f"{case:<11} covered {r['covered']:>9}  {r['seconds']:.3f} s  cpu {r['cpu_seconds']:.3f} s  peak {r['peak_rss_mb']:.0f} MB")
    print(f"\nfit_lighting, {seeds} seeds per row (coefficient error after the albedo-mean normalisation)")
    print(f"{'scene':<7} {'light':<11} {'5% bad':<6} {'coef med':>8} {'coef max':>8} {'shade med':>9} {'s med':>6} {'iters':>5}")
    for row in lighting_table(seeds, args.quick):
        results["lighting"].append(row)
        print(f"{row['scene']:<7} {row['light']:<11} {str(row['corrupted_5pct']):<6} {100 * row['coef_err_median']:>7.1f}% "
              f"{100 * row['coef_err_max']:>7.1f}% {100 * row['shading_err_median']:>8.2f}% {row['seconds_median']:>6.2f} "
              f"{row['iterations_median']:>5.0f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
