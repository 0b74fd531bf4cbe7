"""Hair detection against planted truth: mask precision/recall, orientation, trace count.

Model strands (known roots, lengths, colours) are planted on skin-coloured renders of real photos'
face geometry (../shared/data/photos: landmarks -> pixel surface normals -> shaded textured skin),
and the same scene is rendered at 1, 4 and 16 MP (hairs as wide as the magnification). Then
``detect_hairs`` runs (zones, Gabor bank, H, traces) and is scored:

* pixel precision: H pixels within ``r`` of a planted hair (``r`` = one working pixel);
* pixel recall: planted centre-line pixels within ``r`` of H;
* median orientation error of O on the H pixels that lie on a planted hair;
* traced hairs in the planted zones against planted hairs.

Targets: F1 >= 0.8, median orientation error <= 10 deg, traced count within 20%.

Part 2, the grown strands (``grow_hair``, at 1 MP; the scenes carry no eyelashes): the strands'
projection scored like H (pixel precision against the planted hairs, recall of the planted centre
lines), target F1 >= 0.85; and two more faces on the same geometry: *beard-free* (eyebrows only:
no beard or moustache strand, no lash may grow) and *bare* (nothing planted: no strand at all).

    python benchmarks/hair_detection.py [--json PATH] [--photos 071 028] [--scales 1 2 4] [--quick]
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from lifelike.face.coarse import pixel_surface
from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.hair.orientation import orientation_difference
from lifelike.hair.pipeline import HairOptions, detect_hairs, grow_hair
from lifelike.testing.hair import face_hair_scene
from lifelike.hair.zones import BEARD, EYEBROW, EYELASH, MOUSTACHE
from lifelike.io.images import load_photo
from lifelike.types import Photo

from _common import PHOTOS as DATA  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)


def _pixel_scores(scene, pred: np.ndarray, r: int) -> tuple[float, float, float]:
    """Precision (``pred`` pixels within ``r`` of a planted hair), recall (planted centre-line
    pixels within ``r`` of ``pred``) and F1."""
    h, w = scene.coverage.shape
    truth = scene.coverage > 0.5
    centre = np.zeros((h, w), np.uint8)
    for p in scene.strands_2d:
        cv2.polylines(centre, [np.round(p * 16).astype(np.int32)], False, 1, 1, cv2.LINE_8, 4)
    centre = centre.astype(bool) & (scene.coverage > 0.3)
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    near_truth = cv2.dilate(truth.astype(np.uint8), ker).astype(bool)
    near_pred = cv2.dilate(pred.astype(np.uint8), ker).astype(bool)
    precision = float((pred & near_truth).sum() / max(pred.sum(), 1))
    recall = float((centre & near_pred).sum() / max(centre.sum(), 1))
    return precision, recall, 2 * precision * recall / max(precision + recall, 1e-12)


def score(scene, det) -> dict:
    h, w = scene.coverage.shape
    maps = det.maps
    r = max(1, int(np.ceil(maps.scale)))
    pred = maps.full_resolution(det.hair, (h, w))
    precision, recall, f1 = _pixel_scores(scene, pred, r)
    # Orientation: H pixels on a planted hair, against that hair's direction.
    on = det.hair.copy()
    ys, xs = np.nonzero(on)
    xy = np.clip(np.round(maps.to_photo(np.stack([xs, ys], axis=1))).astype(int), 0, [w - 1, h - 1])
    true_o = scene.orientation[xy[:, 1], xy[:, 0]]
    ok = np.isfinite(true_o)
    err = np.rad2deg(orientation_difference(maps.orientation[ys[ok], xs[ok]], true_o[ok]))
    planted = int(np.isin(scene.region, [BEARD, MOUSTACHE, EYEBROW]).sum())
    traced = int(np.isin(det.region, [BEARD, MOUSTACHE, EYEBROW]).sum())
    return {"precision": precision, "recall": recall, "f1": f1,
            "median_orientation_error_deg": float(np.median(err)) if err.size else float("nan"),
            "planted": planted, "traced": traced, "count_ratio": traced / max(planted, 1)}


def strand_score(scene, res) -> dict:
    """The grown strands' projection against the planted hairs (every region, lashes included)."""
    h, w = scene.coverage.shape
    r = max(1, int(np.ceil(res.maps.scale)))
    drawn = np.zeros((h, w), np.uint8)
    s = res.strands
    for p in (np.split(s.points[:, :2], np.cumsum(s.counts)[:-1]) if s.n_strands else []):
        cv2.polylines(drawn, [np.round(p * 16).astype(np.int32)], False, 1, 1, cv2.LINE_8, 4)
    precision, recall, f1 = _pixel_scores(scene, drawn.astype(bool), r)
    return {"strand_precision": precision, "strand_recall": recall, "strand_f1": f1,
            "lash_strands": int(np.sum(s.region == EYELASH)),
            "beard_strands": int(np.sum(np.isin(s.region, (BEARD, MOUSTACHE)))), "strands": s.n_strands}


def grown_part(name, lm, masks, surface, seed, n_beard, n_brow) -> list[dict]:
    """Part 2: strands grown on the planted scene, a beard-free and a bare one (1 MP)."""
    out = []
    for kind, nb, nw in (("planted", n_beard, n_brow), ("beard-free", 0, n_brow), ("bare", 0, 0)):
        scene = face_hair_scene(lm, masks, surface.normals, np.random.default_rng(seed), n_beard=nb, n_brow=nw,
                                bald=nb == 0 and nw == 0)
        res = grow_hair(Photo(scene.image), scene.landmarks, scene.masks, surface, rng=np.random.default_rng(seed),
                        options=HairOptions(detect_glasses=False))
        row = {"photo": name, "scene": kind, **strand_score(scene, res)}
        out.append(row)
        print(f"{name} {kind:10s} strands {row['strands']:5d} (beard {row['beard_strands']:4d}, lashes "
              f"{row['lash_strands']:3d})  P {row['strand_precision']:.3f}  R {row['strand_recall']:.3f}  "
              f"F1 {row['strand_f1']:.3f}", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--photos", nargs="+", default=["071", "028"])
    ap.add_argument("--scales", nargs="+", type=int, default=[1, 2, 4], help="linear magnifications (1, 4, 16 MP)")
    ap.add_argument("--beard", type=int, default=500, help="planted beard hairs per face")
    ap.add_argument("--brow", type=int, default=50, help="planted eyebrow hairs per face")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="one photo at 1 and 4 MP")
    args = ap.parse_args(argv)
    if args.quick:
        args.photos, args.scales = args.photos[:1], [s for s in args.scales if s <= 2]
    if not DATA.is_dir():
        print(f"skipped: {DATA} is absent (the shared test data)")
        return 0
    rows, grown = [], []
    options = HairOptions(detect_glasses=False)
    for name in args.photos:
        photo = load_photo(DATA / f"{name}.jpg")
        lm = detect_landmarks(photo)
        masks = face_masks(lm, (photo.height, photo.width))
        surface = pixel_surface(lm, masks, (photo.height, photo.width))
        grown += grown_part(name, lm, masks, surface, args.seed, args.beard, args.brow)
        for s in args.scales:
            rng = np.random.default_rng(args.seed)
            scene = face_hair_scene(lm, masks, surface.normals, rng, n_beard=args.beard, n_brow=args.brow, scale=s)
            t0 = time.perf_counter()
            det = detect_hairs(scene.image, scene.landmarks, scene.masks, options=options)
            dt = time.perf_counter() - t0
            row = {"photo": name, "megapixels": scene.image.shape[0] * scene.image.shape[1] / 1e6,
                   "seconds": dt, "working_scale": det.maps.scale, "threshold": det.maps.threshold,
                   **score(scene, det)}
            rows.append(row)
            print(f"{name} {row['megapixels']:5.1f} MP  P {row['precision']:.3f}  R {row['recall']:.3f}  "
                  f"F1 {row['f1']:.3f}  ori {row['median_orientation_error_deg']:5.2f} deg  traced "
                  f"{row['traced']:4d} / planted {row['planted']:4d} ({row['count_ratio']:.2f})  {dt:6.2f} s",
                  flush=True)
    f1 = float(np.mean([r["f1"] for r in rows]))
    ori = float(np.median([r["median_orientation_error_deg"] for r in rows]))
    ratio_ok = all(abs(r["count_ratio"] - 1) <= 0.2 for r in rows)
    print(f"mean F1 {f1:.3f} (target >= 0.8): {'met' if f1 >= 0.8 else 'NOT met'}")
    print(f"median orientation error {ori:.2f} deg (target <= 10): {'met' if ori <= 10 else 'NOT met'}")
    print(f"traced count within 20% in every scene: {'met' if ratio_ok else 'NOT met'}")
    planted = [r for r in grown if r["scene"] == "planted"]
    sf1 = float(np.mean([r["strand_f1"] for r in planted]))
    clean = all(r["beard_strands"] == 0 and r["lash_strands"] == 0 for r in grown if r["scene"] != "planted")
    bare = all(r["strands"] == 0 for r in grown if r["scene"] == "bare")
    lashless = all(r["lash_strands"] == 0 for r in grown)
    print(f"grown strands, mean F1 {sf1:.3f} with no lashes in the scenes (target >= 0.85): "
          f"{'met' if sf1 >= 0.85 else 'NOT met'}; lashes grown on lash-free scenes: {'none' if lashless else 'SOME'}")
    print(f"beard-free faces without beard or lash strands: {'met' if clean else 'NOT met'}; "
          f"bare faces without strands: {'met' if bare else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "grown": grown, "strand_f1": sf1, "mean_f1": f1, "median_orientation_error_deg": ori, "count_within_20pct": ratio_ok,
                       "targets": {"f1": 0.8, "orientation_deg": 10, "count_ratio": 0.2}}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
