"""The hair stage on real photos (issue 4): hairs per region, seconds per step, and scaling.

Part 1, Tables 3.2/3.3 style: the bearded photos 071, 050, 016 and the old man 028 from
../shared/data/photos: hairs up/low with the densified ones in parentheses, per region, and the
seconds of each step (landmarks and the pixel surface are inputs, not timed). Eyelashes in
parentheses are the template lash rows (``lifelike.hair.lashes.lash_rows``), the rest detected.

Part 2, scaling: photo 071 resampled to 1, 4 and 16 MP (landmarks scaled with it): the whole hair
stage's median seconds against the pixel count. Targets: under 10 s at 1000x1000; time growing
no faster than the pixel count up to 16 MP.

    python benchmarks/hair_real.py [--json PATH] [--repeats 3] [--scales 1 2 4] [--pictures DIR] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

from lifelike.face.coarse import pixel_surface
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.hair import grow_hair
from lifelike.hair.synthetic import scale_landmarks
from lifelike.io.images import load_photo
from lifelike.types import Photo

from _common import PHOTOS as DATA  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)


def _inputs(photo):
    lm = detect_landmarks(photo)
    masks = face_masks(lm, (photo.height, photo.width))
    return lm, masks, pixel_surface(lm, masks, (photo.height, photo.width))


def _timed(photo, lm, masks, surface, repeats):
    runs = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = grow_hair(photo, lm, masks, surface, rng=np.random.default_rng(0))
        runs.append((time.perf_counter() - t0, res, time.process_time() - c0))
    total = float(np.median([r[0] for r in runs]))
    steps = {k: float(np.median([r[1].seconds[k] for r in runs])) for k in runs[0][1].seconds}
    steps["cpu_seconds"] = float(np.median([r[2] for r in runs]))
    return total, steps, runs[0][1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--photos", nargs="+", default=["071", "050", "016", "028"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scales", nargs="+", type=int, default=[1, 2, 4], help="linear factors for the scaling part")
    ap.add_argument("--pictures", help="write each photo's hair pictures under this folder")
    ap.add_argument("--quick", action="store_true", help="one run each, scaling to 4 MP only")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats, args.scales = 1, [s for s in args.scales if s <= 2]
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs "
          "(wall seconds on a shared machine; cpu_seconds is this process's CPU time)")
    if not DATA.is_dir():
        print(f"skipped: {DATA} is absent (the shared test data)")
        return 0
    out = {"photos": [], "scaling": [], "load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
    print(f"{'photo':6s} {'res':>9s} {'hairs up':>10s} {'hairs low':>11s} {'beard':>10s} {'moust.':>9s} "
          f"{'brows':>8s} {'lashes':>9s} {'glasses':>7s} {'total s':>8s}")
    for name in args.photos:
        photo = load_photo(DATA / f"{name}.jpg")
        lm, masks, surface = _inputs(photo)
        total, steps, res = _timed(photo, lm, masks, surface, args.repeats)
        c = res.counts
        row = {"photo": name, "size": [photo.width, photo.height], "seconds": total, "steps": steps,
               "counts": c, "glasses": res.zones.has_glasses, "threshold": res.maps.threshold}
        out["photos"].append(row)
        print(f"{name:6s} {photo.width}x{photo.height} {c['up']:5d}({c['up_added']:3d}) {c['low']:6d}({c['low_added']:3d}) "
              f"{c['beard']:5d}({c['beard_added']:3d}) {c['moustache']:4d}({c['moustache_added']:3d}) "
              f"{c['eyebrow']:4d}({c['eyebrow_added']:2d}) {c['eyelash']:4d}({c['eyelash_added']:3d}) "
              f"{str(res.zones.has_glasses):>7s} {total:8.2f}")
        print("       steps: " + ", ".join(f"{k} {v:.2f}" for k, v in steps.items()))
        if args.pictures:
            from lifelike.hair.pictures import save_pictures

            save_pictures(res, photo.pixels, Path(args.pictures) / name, surface_depth=surface.depth)
    base = load_photo(DATA / "071.jpg")
    lm1 = detect_landmarks(base)
    print(f"\nscaling (071 resampled): {'MP':>6s} {'seconds':>8s} {'s per MP':>9s} {'hairs':>6s}")
    for s in args.scales:
        if s == 1:
            photo = base
        else:
            px = cv2.resize(base.pixels, (base.width * s, base.height * s), interpolation=cv2.INTER_CUBIC)
            photo = Photo(np.clip(px, 0, 1), path=base.path)
        lm = scale_landmarks(lm1, s) if s != 1 else lm1
        masks = face_masks(lm, (photo.height, photo.width))
        surface = pixel_surface(lm, masks, (photo.height, photo.width))
        total, steps, res = _timed(photo, lm, masks, surface, args.repeats)
        mp = photo.width * photo.height / 1e6
        out["scaling"].append({"megapixels": mp, "seconds": total, "steps": steps, "strands": res.strands.n_strands})
        print(f"{'':24s} {mp:6.1f} {total:8.2f} {total / mp:9.3f} {res.strands.n_strands:6d}   "
              + ", ".join(f"{k} {v:.2f}" for k, v in steps.items()), flush=True)
    sc = out["scaling"]
    one = next((r for r in out["photos"]), None)
    if one:
        ok = all(r["seconds"] < 10 for r in out["photos"])
        print(f"\nunder 10 s per 1000x1000 photo: {'met' if ok else 'NOT met'} "
              f"(max {max(r['seconds'] for r in out['photos']):.2f} s)")
    if len(sc) > 1:
        growth = [(sc[i]["seconds"] / sc[0]["seconds"]) / (sc[i]["megapixels"] / sc[0]["megapixels"]) for i in range(1, len(sc))]
        print("time ratio / pixel ratio vs the 1 MP run: " + ", ".join(f"{g:.2f}" for g in growth)
              + f" (<= 1 is linear or better): {'met' if all(g <= 1.0 for g in growth) else 'NOT met'}")
        out["growth_vs_linear"] = growth
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
