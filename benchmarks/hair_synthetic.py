"""Thesis protocol of section 3.8 / Table 3.1: recover strands from their 2D points.

150 strands (10 per band of ``lifelike.testing.hair.BANDS``, Fig. 3.4's variety) grow along the
normals of a unit half-sphere; their points are projected orthographically; ``fit_strands``
recovers ``(l, r, theta, g)`` from the 2D points with the known root and normal; the error is the
mean 3D distance between true and recovered points (unit-sphere units).

Targets: mean 3D error <= 0.005 (thesis 0.011), the whole set under 2 s (thesis ~52 s
per case).

Part 2, eyelash roots (section 3.6.5): ``lifelike.testing.hair.eyelash_scene``, lashes on four
synthetic lids (60 px eyes on a curved surface) slanted 25-55 degrees off the lid normal with the
first 15-40 % of each lash hidden; ``fit_lashes`` with the root's lid parameter ``t`` optimised
("slide") against the same fit with ``t`` fixed at the lid point nearest the trace's start (what
snapping the root afterwards gives): root error and mean 3D point error in pixels.

Part 3, long beards (``benchmarks/hair_long_beard.py``): long white and dark beards drawn hanging
0.55 face sizes below the chin over shirts of a similar and a different colour, and short beards over
a dark sweater, on one photo's face geometry; length recall, precision and the short beards' strand
points below the zone; a contact sheet (``--long-beard-sheet``). Skipped without the shared data.

    python benchmarks/hair_synthetic.py [--json PATH] [--repeats 3] [--per-band 10] [--seed 0] [--lashes-per-lid 30]
        [--long-beard-sheet PNG] [--no-long-beards]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from lifelike.hair.fitting import fit_strands
from lifelike.hair.lashes import LID_NAMES, assign_lids, fit_lashes
from lifelike.testing.hair import BANDS, eyelash_scene, half_sphere_strands

import hair_long_beard  # noqa: E402  (beside this script)


def run(per_band: int, seed: int, repeats: int) -> dict:
    rng = np.random.default_rng(seed)
    truth = half_sphere_strands(rng, per_band)
    times, cpu, fit = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fit = fit_strands(truth.points[..., :2], truth.roots, truth.normals, np.pi / 2)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    err = np.linalg.norm(fit.points() - truth.points, axis=2).mean(axis=1)
    bands = []
    for b, spec in enumerate(BANDS):
        sel = truth.band == b
        bands.append({"band": spec[0], "strands": int(sel.sum()), "mean_3d_error": float(err[sel].mean()),
                      "median_3d_error": float(np.median(err[sel])),
                      "length_error": float(np.mean(np.abs(fit.length[sel] - truth.length[sel]))),
                      "radius_error": float(np.mean(np.abs(fit.radius[sel] - truth.radius[sel]))),
                      "gravity_error": float(np.mean(np.abs(fit.gravity[sel] - truth.gravity[sel])))})
    return {"strands": int(err.size), "mean_3d_error": float(err.mean()), "median_3d_error": float(np.median(err)),
            "p95_3d_error": float(np.percentile(err, 95)), "seconds_median": float(np.median(times)),
            "seconds_all": times,
            "cpu_seconds_median": float(np.median(cpu)), "load_average": os.getloadavg()[0], "targets": {"mean_3d_error": 0.005, "seconds": 2.0},
            "thesis": {"mean_3d_error": 0.011, "seconds_per_case": 52.17}, "bands": bands}


def run_lashes(per_lid: int, seed: int, repeats: int) -> dict:
    scene = eyelash_scene(np.random.default_rng(seed), per_lid)
    lid, t0, keep = assign_lids(scene.lids, list(scene.observed))
    times, fit = [], None
    for _ in range(repeats):
        t_start = time.perf_counter()
        fit, _ = fit_lashes(scene.observed, scene.lids, lid, t0, scene.elevation)
        times.append(time.perf_counter() - t_start)
    fixed, _ = fit_lashes(scene.observed, scene.lids, lid, t0, scene.elevation, slide=0.0)
    root_slide = np.linalg.norm(fit.roots - scene.roots, axis=1)
    root_fixed = np.linalg.norm(fixed.roots - scene.roots, axis=1)
    pt_slide = np.linalg.norm(fit.points() - scene.points, axis=2).mean(axis=1)
    pt_fixed = np.linalg.norm(fixed.points() - scene.points, axis=2).mean(axis=1)
    rows = []
    for v in range(scene.lids.n_lids):
        sel = lid == v
        rows.append({"lid": LID_NAMES[v], "lashes": int(sel.sum()), "root_error_fixed": float(root_fixed[sel].mean()),
                     "root_error_slide": float(root_slide[sel].mean()),
                     "root_error_slide_p95": float(np.percentile(root_slide[sel], 95)),
                     "point_error_fixed": float(pt_fixed[sel].mean()), "point_error_slide": float(pt_slide[sel].mean()),
                     "curl_true": float(scene.curl[v]), "curl_fitted": float(np.median(fit.gravity[sel]))})
    return {"lashes": int(lid.size), "kept_as_lashes": int(keep.sum()), "eye_width_px": 60.0,
            "root_error_fixed": float(root_fixed.mean()), "root_error_slide": float(root_slide.mean()),
            "root_error_slide_median": float(np.median(root_slide)),
            "point_error_fixed": float(pt_fixed.mean()), "point_error_slide": float(pt_slide.mean()),
            "seconds_median": float(np.median(times)), "lids": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--per-band", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--lashes-per-lid", type=int, default=30)
    ap.add_argument("--long-beard-sheet", default="hair_long_beard.png")
    ap.add_argument("--no-long-beards", action="store_true", help="skip part 3")
    args = ap.parse_args(argv)
    res = run(args.per_band, args.seed, args.repeats)
    print(f"{'band':28s} {'n':>3s} {'mean err':>9s} {'median':>9s} {'|dl|':>8s} {'|dr|':>8s} {'|dg|':>7s}")
    for b in res["bands"]:
        print(f"{b['band']:28s} {b['strands']:3d} {b['mean_3d_error']:9.5f} {b['median_3d_error']:9.5f} "
              f"{b['length_error']:8.5f} {b['radius_error']:8.5f} {b['gravity_error']:7.4f}")
    print(f"{'all':28s} {res['strands']:3d} {res['mean_3d_error']:9.5f} {res['median_3d_error']:9.5f}")
    ok_err = res["mean_3d_error"] <= 0.005
    ok_t = res["seconds_median"] < 2.0
    print(f"mean 3D error {res['mean_3d_error']:.5f} (target <= 0.005, thesis 0.011): {'met' if ok_err else 'NOT met'}")
    print(f"seconds for the set (median of {len(res['seconds_all'])}): {res['seconds_median']:.3f} "
          f"(target < 2): {'met' if ok_t else 'NOT met'}; CPU {res['cpu_seconds_median']:.3f} s, "
          f"load average {res['load_average']:.1f} on {os.cpu_count()} CPUs")
    lash = res["eyelash_roots"] = run_lashes(args.lashes_per_lid, args.seed, args.repeats)
    print(f"\neyelash roots, {lash['lashes']} lashes on 4 lids (60 px eyes), px: root fixed at the nearest lid "
          "point vs sliding along the lid in the fit")
    print(f"{'lid':12s} {'n':>3s} {'root fixed':>10s} {'root slide':>10s} {'p95':>6s} {'pts fixed':>9s} "
          f"{'pts slide':>9s} {'curl true':>9s} {'fitted':>7s}")
    for r in lash["lids"] + [{"lid": "all", "lashes": lash["lashes"], "root_error_fixed": lash["root_error_fixed"],
                              "root_error_slide": lash["root_error_slide"], "root_error_slide_p95": float("nan"),
                              "point_error_fixed": lash["point_error_fixed"],
                              "point_error_slide": lash["point_error_slide"], "curl_true": float("nan"),
                              "curl_fitted": float("nan")}]:
        print(f"{r['lid']:12s} {r['lashes']:3d} {r['root_error_fixed']:10.3f} {r['root_error_slide']:10.3f} "
              f"{r['root_error_slide_p95']:6.3f} {r['point_error_fixed']:9.3f} {r['point_error_slide']:9.3f} "
              f"{r['curl_true']:9.3f} {r['curl_fitted']:7.3f}")
    print(f"{lash['kept_as_lashes']}/{lash['lashes']} traces kept as lashes; fit {lash['seconds_median']:.3f} s")
    if not args.no_long_beards and hair_long_beard.DATA.is_dir():
        print("\nlong beards (drawn silhouettes on the face geometry of photo 028)")
        res["long_beards"] = hair_long_beard.run("028", args.seed, args.long_beard_sheet, held_out=False)
        hair_long_beard.report(res["long_beards"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
