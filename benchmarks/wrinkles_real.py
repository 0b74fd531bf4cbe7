"""Wrinkle recovery on real photos (issue 3, the thesis's Table 2.2 columns).

The shared photos (028 old man, 071, 050 and 016 bearded, 050/016 with glasses) and the astronaut
(scikit-image), at native size and 2x (``--quick``: native only), with the hair stage's mask H as in the pipeline (``--no-hair``: without).
Per photo and method: nW, E(d)_tot
and E(d)_wri of the coarse surface and the detailed one (Eq. (2.10) as a mean, each method's own
albedo for both), the stage's seconds, and how long the face and hair-map stages took to give it its inputs.
Pictures go to ``--out`` (default ``benchmarks/results/wrinkles``): wrinkle picture (Fig. 2.2),
coarse-vs-detailed side-by-side, and for 028 front and side renders of the coarse and detailed
*geometry*.

Run: ``python benchmarks/wrinkles_real.py [--quick] [--json PATH] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from lifelike.detail import METHODS, recover_detail
from lifelike.detail.maps import render_views, side_by_side, wrinkle_picture
from lifelike.face.coarse import pixel_surface
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.io.images import load_photo, photo_from_array
from lifelike.lighting import fit_lighting

from _common import PHOTOS  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)


def photos(quick: bool):
    import skimage.data

    items = [(name, load_photo(PHOTOS / f"{name}.jpg")) for name in ("028", "071", "050", "016") if (PHOTOS / f"{name}.jpg").exists()]
    items.append(("astronaut", photo_from_array(skimage.data.astronaut())))
    for name, photo in items:
        yield name, 1, photo
        if not quick:
            big = cv2.resize(photo.pixels, (photo.width * 2, photo.height * 2), interpolation=cv2.INTER_CUBIC)
            yield name, 2, photo_from_array(np.clip(big, 0, 1))


def save(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="native sizes only")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "wrinkles")
    ap.add_argument("--no-hair", action="store_true",
                    help="do not give the stage the hair stage's mask H (the pipeline always does)")
    args = ap.parse_args(argv)
    if not PHOTOS.exists():
        print(f"note: {PHOTOS} is absent; only the astronaut runs", file=sys.stderr)
    rows = []
    for name, factor, photo in photos(args.quick):
        t0 = time.perf_counter()
        landmarks = detect_landmarks(photo)
        shape = (photo.height, photo.width)
        masks = face_masks(landmarks, shape)
        surface = pixel_surface(landmarks, masks, shape)
        lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
        hair = None
        if not args.no_hair:  # as the pipeline: H before the detail stage, so beards are not wrinkles
            from lifelike.hair.pipeline import HairOptions, detect_hairs

            hair = detect_hairs(photo.pixels, landmarks, masks, options=HairOptions()).hair_mask(shape)
        face_s = time.perf_counter() - t0
        for method in METHODS:
            r = recover_detail(photo.pixels, surface, lighting, masks, hair_mask=hair, method=method)
            row = {"photo": name, "scale": factor, "size": f"{photo.width}x{photo.height}", "method": method,
                   "hair_mask": hair is not None,
                   "nW": r.n_wrinkles, "dropped_under_3px": r.n_dropped, "E_tot_coarse": r.energy_total_coarse,
                   "E_tot": r.energy_total, "E_wri_coarse": r.energy_wrinkle_coarse, "E_wri": r.energy_wrinkle,
                   "E_wri_reduction": 1 - r.energy_wrinkle / r.energy_wrinkle_coarse if r.n_wrinkles else 0.0,
                   "seconds": r.seconds, "face_stage_s": face_s}
            rows.append(row)
            print(f"  {name} x{factor} {method:8s} nW {r.n_wrinkles:4d} E_wri {r.energy_wrinkle_coarse:.3e}->{r.energy_wrinkle:.3e} "
                  f"({row['E_wri_reduction']:.1%}) {r.seconds:.2f}s", file=sys.stderr, flush=True)
            if factor == 1:
                save(args.out / f"{name}_{method}_wrinkles.png", wrinkle_picture(photo.pixels, r))
                save(args.out / f"{name}_{method}_coarse_vs_detailed.png", side_by_side(r, surface, lighting.coefficients))
                if name == "028" and method == "residual":
                    coarse = render_views(surface.depth, surface)
                    detailed = render_views(r.depth, surface)
                    save(args.out / "028_geometry_front_side.png",
                         np.concatenate([np.concatenate(coarse, axis=1), np.concatenate(detailed, axis=1)], axis=0))
    cols = ["photo", "scale", "size", "method", "nW", "E_tot_coarse", "E_tot", "E_wri_coarse", "E_wri",
            "E_wri_reduction", "seconds", "face_stage_s"]
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    for method in METHODS:
        sel = [r for r in rows if r["method"] == method]
        print(f"{method}: min E_wri reduction {min(r['E_wri_reduction'] for r in sel):.1%}, "
              f"median seconds {np.median([r['seconds'] for r in sel]):.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
