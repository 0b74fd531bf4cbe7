"""Thesis protocol of section 3.8 / Table 3.1: recover strands from their 2D points.

150 strands (10 per band of ``lifelike.hair.synthetic.BANDS``, Fig. 3.4's variety) grow along the
normals of a unit half-sphere; their points are projected orthographically; ``fit_strands``
recovers ``(l, r, theta, g)`` from the 2D points with the known root and normal; the error is the
mean 3D distance between true and recovered points (unit-sphere units).

Targets (issue 4): mean 3D error <= 0.005 (thesis 0.011), the whole set under 2 s (thesis ~52 s
per case).

    python benchmarks/hair_synthetic.py [--json PATH] [--repeats 3] [--per-band 10] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from lifelike.hair.fitting import fit_strands
from lifelike.hair.synthetic import BANDS, half_sphere_strands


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--per-band", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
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
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
