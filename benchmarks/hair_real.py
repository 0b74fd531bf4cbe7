"""The hair stage on the labelled real portraits: glasses, facial hair found and not invented, seconds.

Over every photo of ../shared/data/photos with a line in ``labels.jsonl`` (glasses none / clear /
sun, facial_hair none / stubble / moustache / goatee / beard / full):

* glasses: precision and recall of ``present`` (clear or sun), and tinted told from clear on the
  photos with glasses that were found;
* facial hair present (moustache, goatee, beard, full against none): precision and recall; stubble,
  the uncertain class, is scored on its own (share called present);
* on ``none`` faces: the strands rooted below the nose (the line through the nose's base across
  the face); the target is none;
* on beard / full faces: the share of the beard zone that the photo shows as hair which strands
  cover. "Shows as hair" is measured independently of the hair stage: beard-zone pixels whose
  smoothed CIELAB colour is farther from the person's own skin (the median of the upper cheeks
  beside the nose) than ``max(10, 3 x`` that skin's own spread``)``; a pixel is covered when a
  beard or moustache strand's projection passes within 0.01 face sizes;
* the hair stage's seconds (``grow_hair`` without a reused detection: both hair stages), wall and
  this process's CPU time, median over photos;
* every figure also on two halves of the set (odd and even photo numbers) as a check that a
  figure does not hang on a few photos.

A contact sheet (``--sheet``, default ``hair_real.png`` beside the JSON or in the current folder)
shows every photo's face with its strands projected on it (red beard, orange moustache, blue
brows, green lashes) and the label / verdict written under it, wrong verdicts in red.

Part 2, scaling (``--scales 1 2 4``, off by default): photo 071 resampled, the whole hair stage's
median seconds against the pixel count.

    python benchmarks/hair_real.py [--json PATH] [--sheet PNG] [--photos 071 050] [--repeats 1] [--scales 1 2 4]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

from lifelike.cache import cache_dir
from lifelike.errors import NoFaceError
from lifelike.face.coarse import pixel_surface
from lifelike.face.landmarks import IBUG68, detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.hair import grow_hair
from lifelike.hair.facial import skin_reference
from lifelike.testing.hair import scale_landmarks
from lifelike.hair.zones import BEARD, MOUSTACHE, face_axes, hair_zones
from lifelike.io.images import load_photo
from lifelike.types import Landmarks, Photo

from _common import PHOTOS as DATA  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)
PRESENT = ("moustache", "goatee", "beard", "full")
_COLOURS = {0: (230, 40, 40), 1: (240, 160, 20), 2: (40, 110, 240), 3: (30, 200, 90)}


def _landmarks(photo: Photo, path: Path) -> Landmarks:
    """The photo's landmarks, kept in the user cache between runs (keyed by the file's bytes)."""
    import mediapipe

    key = hashlib.sha256(path.read_bytes() + mediapipe.__version__.encode()).hexdigest()[:16]
    entry = cache_dir() / "bench_hair_real" / f"{path.stem}-{key}.npz"
    if entry.is_file():
        with np.load(entry) as z:
            return Landmarks(points=z["points"], box=z["box"], confidence=float(z["confidence"]),
                             face_index=int(z["face_index"]), n_faces=int(z["n_faces"]))
    lm = detect_landmarks(photo)
    entry.parent.mkdir(parents=True, exist_ok=True)
    np.savez(entry, points=lm.points, box=lm.box, confidence=lm.confidence, face_index=lm.face_index,
             n_faces=lm.n_faces)
    return lm


def _glasses(res) -> tuple[bool, bool | None, float | None]:
    g = getattr(res, "glasses", None)
    if g is not None:
        return bool(g.present), bool(g.tinted), float(g.confidence)
    return bool(res.zones.has_glasses), None, None


def _facial_hair_present(res) -> bool:
    fh = getattr(res, "facial_hair", None)
    if fh is not None:
        return bool(fh.present)
    return bool(res.counts["beard"] + res.counts["moustache"] > 0)


def _split(strands):
    return np.split(strands.points, np.cumsum(strands.counts)[:-1]) if strands.n_strands else []


def _below_nose(res, lm: Landmarks) -> int:
    """Strands whose root lies below the line through the nose's base, across the face."""
    pts = lm.points[:, :2]
    _, down = face_axes(pts)
    base = pts[IBUG68[33]]
    roots = np.array([p[0, :2] for p in _split(res.strands)]).reshape(-1, 2)
    return int(np.sum((roots - base) @ down > 0))


def _photo_hair(photo: Photo, lm: Landmarks, masks) -> np.ndarray:
    """Beard-zone pixels that differ in colour from the person's own skin (the benchmark's reference)."""
    zones = hair_zones(lm, masks, detect_glasses=False)
    beard = np.isin(zones.label, (BEARD, MOUSTACHE))
    lab = cv2.cvtColor(np.ascontiguousarray(photo.pixels, np.float32), cv2.COLOR_RGB2LAB)
    lab = cv2.medianBlur(lab, 5)
    cheek = skin_reference(lm, masks, zones.label < 0)
    ref = lab[cheek]
    med = np.median(ref, axis=0)
    spread = np.median(np.linalg.norm(ref - med, axis=1))
    dist = np.linalg.norm(lab - med, axis=-1)
    return beard & (dist > max(10.0, 3.0 * spread))


def _coverage(res, lm: Landmarks, photo_hair: np.ndarray) -> float:
    if not photo_hair.any():
        return float("nan")
    drawn = np.zeros(photo_hair.shape, np.uint8)
    for p, reg in zip(_split(res.strands), res.strands.region):
        if reg in (BEARD, MOUSTACHE):
            cv2.polylines(drawn, [np.round(p[:, :2]).astype(np.int32)], False, 1, 1)
    r = max(1, int(round(0.01 * lm.face_size)))
    drawn = cv2.dilate(drawn, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return float((drawn.astype(bool) & photo_hair).sum() / photo_hair.sum())


def _tile(photo: Photo, lm: Landmarks, res, lines: list[tuple[str, bool]], size: int = 300) -> np.ndarray:
    img = np.clip(photo.pixels * 255, 0, 255).astype(np.uint8).copy()
    for p, reg in zip(_split(res.strands), res.strands.region):
        cv2.polylines(img, [np.round(p[:, :2]).astype(np.int32)], False, _COLOURS[int(reg)], 1, cv2.LINE_AA)
    x0, y0, x1, y1 = lm.box
    c, half = np.array([(x0 + x1) / 2, (y0 + y1) / 2 + 0.08 * (y1 - y0)]), 0.68 * max(x1 - x0, y1 - y0)
    a = np.round(c - half).astype(int)
    b = np.round(c + half).astype(int)
    pad = int(max(0, -a.min(), (b - [photo.width, photo.height]).max()))
    if pad:
        img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    crop = img[a[1] + pad:b[1] + pad, a[0] + pad:b[0] + pad]
    crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)
    band = np.full((16 * len(lines) + 4, size, 3), 255, np.uint8)
    for i, (text, ok) in enumerate(lines):
        cv2.putText(band, text, (4, 14 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 110, 0) if ok else (210, 0, 0),
                    1, cv2.LINE_AA)
    return np.vstack([crop, band])


def _no_face_row(lab: dict) -> dict:
    return {"photo": lab["name"], "label_glasses": lab["glasses"], "label_facial_hair": lab["facial_hair"],
            "pose": lab["pose"], "glasses": False, "tinted": None, "glasses_confidence": None, "facial_hair": False,
            "below_nose": 0, "coverage": float("nan"), "counts": {}, "seconds": 0.0, "cpu_seconds": 0.0,
            "steps": {}, "no_face": True}


def _no_face_tile(photo: Photo, lab: dict, size: int = 300) -> np.ndarray:
    crop = cv2.resize(np.clip(photo.pixels * 255, 0, 255).astype(np.uint8), (size, size), interpolation=cv2.INTER_AREA)
    band = np.full((68, size, 3), 255, np.uint8)
    for i, text in enumerate((f"{lab['name']} {lab['pose']}: no face found",
                              f"glasses {lab['glasses']}, hair {lab['facial_hair']}")):
        cv2.putText(band, text, (4, 14 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (210, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([crop, band])


def _sheet(tiles: list[np.ndarray], cols: int = 8) -> np.ndarray:
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // cols)
    out = np.full((rows * (h + 4), cols * (w + 4), 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, cols)
        out[r * (h + 4):r * (h + 4) + t.shape[0], c * (w + 4):c * (w + 4) + t.shape[1]] = t
    return out


def _rate(num: int, den: int) -> float:
    return float(num / den) if den else float("nan")


def _scores(rows: list[dict]) -> dict:
    g_true = [r for r in rows if r["label_glasses"] != "none"]
    g_pred = [r for r in rows if r["glasses"]]
    g_tp = [r for r in g_true if r["glasses"]]
    tint = [r for r in g_tp if r["tinted"] is not None]
    pos = [r for r in rows if r["label_facial_hair"] in PRESENT]
    neg = [r for r in rows if r["label_facial_hair"] == "none"]
    stub = [r for r in rows if r["label_facial_hair"] == "stubble"]
    tp = sum(r["facial_hair"] for r in pos)
    fp = sum(r["facial_hair"] for r in neg)
    below = [r["below_nose"] for r in neg]
    timed = [r for r in rows if not r.get("no_face")]
    cover = [r["coverage"] for r in rows if r["label_facial_hair"] in ("beard", "full") and np.isfinite(r["coverage"])]
    return {
        "photos": len(rows),
        "glasses_precision": _rate(len(g_tp), len(g_pred)), "glasses_recall": _rate(len(g_tp), len(g_true)),
        "glasses_tp_fp_fn": [len(g_tp), len(g_pred) - len(g_tp), len(g_true) - len(g_tp)],
        "tinted_accuracy": _rate(sum(r["tinted"] == (r["label_glasses"] == "sun") for r in tint), len(tint)),
        "tinted_scored": len(tint),
        "facial_hair_precision": _rate(tp, tp + fp), "facial_hair_recall": _rate(tp, len(pos)),
        "facial_hair_tp_fp_fn": [tp, fp, len(pos) - tp],
        "stubble_called_present": _rate(sum(r["facial_hair"] for r in stub), len(stub)), "stubble_photos": len(stub),
        "none_faces_with_strands_below_nose": int(sum(b > 0 for b in below)), "none_faces": len(neg),
        "none_below_nose_median": float(np.median(below)) if below else float("nan"),
        "none_below_nose_max": int(max(below)) if below else 0,
        "beard_coverage_median": float(np.median(cover)) if cover else float("nan"),
        "beard_coverage_min": float(min(cover)) if cover else float("nan"),
        "beard_photos": len(cover),
        "no_face": int(sum(r.get("no_face", False) for r in rows)),
        "hair_seconds_median": float(np.median([r["seconds"] for r in timed])) if timed else float("nan"),
        "hair_cpu_seconds_median": float(np.median([r["cpu_seconds"] for r in timed])) if timed else float("nan"),
        "hair_seconds_max": float(max(r["seconds"] for r in timed)) if timed else float("nan"),
    }


def _timed(photo, lm, masks, surface, repeats):
    runs = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = grow_hair(photo, lm, masks, surface, rng=np.random.default_rng(0))
        runs.append((time.perf_counter() - t0, time.process_time() - c0, res))
    return float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs])), runs[0][2]


def _labelled(names):
    labels = [json.loads(line) for line in (DATA / "labels.jsonl").read_text().splitlines() if line.strip()]
    labels = [dict(lab, name=Path(lab["photo"]).stem) for lab in labels]
    if names:
        labels = [lab for lab in labels if lab["name"] in names]
    return labels


def _print_scores(title: str, s: dict) -> None:
    print(f"\n{title} ({s['photos']} photos)")
    print(f"  glasses precision {s['glasses_precision']:.3f} (target >= 0.95), recall {s['glasses_recall']:.3f} "
          f"(>= 0.9), tp/fp/fn {s['glasses_tp_fp_fn']}; tinted told from clear {s['tinted_accuracy']:.3f} "
          f"(>= 0.9) on {s['tinted_scored']}")
    print(f"  facial hair precision {s['facial_hair_precision']:.3f} (>= 0.9), recall {s['facial_hair_recall']:.3f} "
          f"(>= 0.9), tp/fp/fn {s['facial_hair_tp_fp_fn']}; stubble called present "
          f"{s['stubble_called_present']:.2f} of {s['stubble_photos']}")
    print(f"  none faces with strands below the nose: {s['none_faces_with_strands_below_nose']} of {s['none_faces']} "
          f"(target 0; median {s['none_below_nose_median']:.0f}, max {s['none_below_nose_max']})")
    print(f"  beard/full coverage of the photo's beard hair: median {s['beard_coverage_median']:.3f}, "
          f"min {s['beard_coverage_min']:.3f} on {s['beard_photos']} (target >= 0.70)")
    print(f"  hair seconds median {s['hair_seconds_median']:.2f} wall / {s['hair_cpu_seconds_median']:.2f} CPU, "
          f"max {s['hair_seconds_max']:.2f} wall (target < 5); photos with no face found: {s['no_face']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--sheet", help="contact sheet PNG (default: beside --json, else ./hair_real.png)")
    ap.add_argument("--photos", nargs="*", help="only these photo names (default: every labelled photo)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--scales", nargs="*", type=int, default=[], help="linear factors for the scaling part")
    args = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs "
          "(wall seconds on a shared machine; cpu_seconds is this process's CPU time)")
    if not (DATA / "labels.jsonl").is_file():
        print(f"skipped: {DATA} is absent (the shared test data)")
        return 0
    rows, tiles = [], []
    print(f"{'photo':6s} {'glasses':>8s} {'found':>12s} {'beard':>9s} {'found':>6s} {'below':>6s} {'cover':>6s} "
          f"{'strands':>8s} {'s':>6s} {'cpu':>6s}")
    for lab in _labelled(args.photos):
        path = DATA / lab["photo"]
        photo = load_photo(path)
        try:
            lm = _landmarks(photo, path)
        except NoFaceError:
            rows.append(_no_face_row(lab))
            tiles.append(_no_face_tile(photo, lab))
            print(f"{lab['name']:6s} no face found (scored as no glasses, no facial hair)", flush=True)
            continue
        masks = face_masks(lm, (photo.height, photo.width))
        surface = pixel_surface(lm, masks, (photo.height, photo.width))
        wall, cpu, res = _timed(photo, lm, masks, surface, args.repeats)
        present, tinted, conf = _glasses(res)
        fh = _facial_hair_present(res)
        cover = _coverage(res, lm, _photo_hair(photo, lm, masks))
        row = {"photo": lab["name"], "label_glasses": lab["glasses"], "label_facial_hair": lab["facial_hair"],
               "pose": lab["pose"], "glasses": present, "tinted": tinted, "glasses_confidence": conf,
               "facial_hair": fh, "below_nose": _below_nose(res, lm), "coverage": cover, "counts": res.counts,
               "seconds": wall, "cpu_seconds": cpu, "steps": res.seconds}
        extra = getattr(res, "facial_hair", None)
        if extra is not None:
            row["facial_hair_summary"] = extra.summary()
        rows.append(row)
        g_ok = present == (lab["glasses"] != "none") and (not present or tinted is None
                                                            or tinted == (lab["glasses"] == "sun"))
        fh_ok = lab["facial_hair"] == "stubble" or fh == (lab["facial_hair"] in PRESENT)
        found_g = ("no" if not present else ("sun" if tinted else "clear" if tinted is not None else "yes"))
        kind = getattr(extra, "kind", "yes" if fh else "no") if extra is not None else ("yes" if fh else "no")
        lines = [(f"{lab['name']} {lab['pose']}", True),
                 (f"glasses {lab['glasses']} -> {found_g}" + (f" {conf:.2f}" if conf is not None else ""), g_ok),
                 (f"hair {lab['facial_hair']} -> {kind}; below nose {row['below_nose']}",
                  fh_ok and (lab["facial_hair"] != "none" or row["below_nose"] == 0)),
                 (f"strands {res.strands.n_strands}, cover {cover:.2f}" if np.isfinite(cover)
                  else f"strands {res.strands.n_strands}", True)]
        tiles.append(_tile(photo, lm, res, lines))
        print(f"{lab['name']:6s} {lab['glasses']:>8s} {found_g:>7s} {'' if conf is None else f'{conf:4.2f}':>4s} "
              f"{lab['facial_hair']:>9s} {str(fh):>6s} {row['below_nose']:6d} {cover:6.2f} "
              f"{res.strands.n_strands:8d} {wall:6.2f} {cpu:6.2f}", flush=True)
    out = {"load_average": os.getloadavg()[0], "cpus": os.cpu_count(), "photos": rows, "scores": _scores(rows)}
    _print_scores("all photos", out["scores"])
    for half, parity in (("odd", 1), ("even", 0)):
        part = [r for r in rows if r["photo"].isdigit() and int(r["photo"]) % 2 == parity]
        if part:
            out[f"scores_{half}"] = _scores(part)
            _print_scores(f"{half} photo numbers", out[f"scores_{half}"])
    sheet = Path(args.sheet) if args.sheet else (Path(args.json).with_suffix(".png") if args.json
                                                   else Path("hair_real.png"))
    cv2.imwrite(str(sheet), cv2.cvtColor(_sheet(tiles), cv2.COLOR_RGB2BGR))
    print(f"\ncontact sheet: {sheet}")
    if args.scales:
        out["scaling"] = _scaling(args.scales, args.repeats)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2, default=float)
    return 0


def _scaling(scales, repeats) -> list[dict]:
    base = load_photo(DATA / "071.jpg")
    lm1 = _landmarks(base, DATA / "071.jpg")
    out = []
    print(f"\nscaling (071 resampled): {'MP':>6s} {'seconds':>8s} {'cpu':>6s} {'strands':>8s}")
    for s in scales:
        photo = base
        if s != 1:
            px = cv2.resize(base.pixels, (base.width * s, base.height * s), interpolation=cv2.INTER_CUBIC)
            photo = Photo(np.clip(px, 0, 1), path=base.path)
        lm = scale_landmarks(lm1, s) if s != 1 else lm1
        masks = face_masks(lm, (photo.height, photo.width))
        surface = pixel_surface(lm, masks, (photo.height, photo.width))
        wall, cpu, res = _timed(photo, lm, masks, surface, repeats)
        mp = photo.width * photo.height / 1e6
        out.append({"megapixels": mp, "seconds": wall, "cpu_seconds": cpu, "strands": res.strands.n_strands})
        print(f"{'':24s} {mp:6.1f} {wall:8.2f} {cpu:6.2f} {res.strands.n_strands:8d}", flush=True)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
