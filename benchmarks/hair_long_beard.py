"""Long beards with known silhouettes (section 3.6): does the grown beard hang as far as the drawn one?

On the geometry of a real photo's face (landmarks -> pixel surface, canvas extended below so that
the chest shows), a skin-coloured render (``lifelike.testing.hair.face_hair_scene``: a short planted
beard in the beard zone) gets a shirt below the neck and, in the long scenes, a long beard drawn
over it: strands rooted on the chin hanging down to a tapering silhouette 0.55 face sizes below the
chin. Scenes: white and dark long beards over a shirt of a similar and of a different colour, and
short beards (white and dark) over a dark sweater (nothing may grow down).

Scores (``grow_hair`` with default options):

* length recall: how far below the beard zone's edge the grown strands reach (98th percentile of
  their points' rows) over how far the drawn beard does (98th percentile of its covered rows);
* precision: share of grown strand points below the zone's edge that lie within the drawn beard's
  silhouette (its coverage closed and grown by 0.01 face sizes);
* area recall: share of the drawn silhouette below the zone's edge within 0.01 face sizes of a
  grown strand point (reported, no target yet);
* short scenes: grown strand points more than 0.03 face sizes below the zone's edge (target 0).

Targets: length recall >= 0.8, precision >= 0.9 on the long scenes, 0 points on the short ones.

Held-out scenes (``HELD_OUT``, scored and printed apart, same targets): a grey beard over a
striped and over a checked shirt, a dark beard over a dark ribbed knit (vertical ribs: coherent
like hair), a dark beard 0.35 face sizes deep, and a short grey beard over the ribbed knit; then
a grey beard over slanted pinstripes and a long and a short dark beard over corduroy.

    python benchmarks/hair_long_beard.py [--json PATH] [--photo 028] [--seed 0] [--sheet PATH] [--no-held-out]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from lifelike.face.coarse import pixel_surface
from lifelike.face.landmarks import IBUG68, detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.hair.pipeline import HairOptions, grow_hair
from lifelike.hair.zones import BEARD, hair_zones
from lifelike.io.images import load_photo
from lifelike.testing.hair import draw_strands, face_hair_scene
from lifelike.types import Photo

from _common import PHOTOS as DATA  # noqa: E402

WHITE, DARK = (0.86, 0.85, 0.82), (0.13, 0.10, 0.08)
#: name, long beard colour (None: short beard only), short beard colour, shirt colour.
SCENES = (
    ("long white / white shirt", WHITE, WHITE, (0.80, 0.80, 0.78)),
    ("long white / dark sweater", WHITE, WHITE, (0.12, 0.13, 0.17)),
    ("long dark / dark sweater", DARK, DARK, (0.15, 0.12, 0.10)),
    ("long dark / light shirt", DARK, DARK, (0.62, 0.70, 0.80)),
    ("short dark / dark sweater", None, DARK, (0.12, 0.13, 0.17)),
    ("short white / dark sweater", None, WHITE, (0.12, 0.13, 0.17)),
)
GREY = (0.55, 0.54, 0.52)
#: Held out (added after the method was settled, never tuned on): + the shirt's pattern and the
#: long beard's depth below the chin (face sizes).
HELD_OUT = (
    ("held-out grey / striped shirt", GREY, GREY, (0.60, 0.66, 0.78), "stripes", 0.55),
    ("held-out dark / ribbed knit", DARK, DARK, (0.15, 0.12, 0.10), "ribs", 0.55),
    ("held-out dark / dark, 0.35 deep", DARK, DARK, (0.15, 0.12, 0.10), "plain", 0.35),
    ("held-out grey / checked shirt", GREY, GREY, (0.45, 0.30, 0.28), "check", 0.45),
    ("held-out short grey / ribbed knit", None, GREY, (0.15, 0.12, 0.10), "ribs", 0.55),
    # Added after the repeat test was settled (never tuned on): stripes slanted within the
    # orientation test's reach, corduroy's wide wales.
    ("held-out grey / slanted pinstripes", GREY, GREY, (0.30, 0.32, 0.40), "slant", 0.55),
    ("held-out dark / corduroy", DARK, DARK, (0.35, 0.24, 0.15), "cord", 0.50),
    ("held-out short dark / corduroy", None, DARK, (0.35, 0.24, 0.15), "cord", 0.55),
)


def geometry(name: str, below: float = 0.9):
    """Landmarks of photo ``name`` on a canvas extended ``below`` face sizes under the chin."""
    photo = load_photo(DATA / f"{name}.jpg")
    lm = detect_landmarks(photo)
    chin = float(lm.points[IBUG68[8], 1])
    h = int(max(photo.height, chin + below * lm.face_size))
    shape = (h, photo.width)
    masks = face_masks(lm, shape)
    return lm, masks, pixel_surface(lm, masks, shape)


def _pattern(kind: str, xx: np.ndarray, yy: np.ndarray, face: float) -> np.ndarray:
    """The shirt's brightness pattern: plain, vertical stripes (0.05 face sizes), a ribbed knit
    (vertical ribs 0.012 face sizes apart), pinstripes slanted 20 degrees (0.03 face sizes apart),
    corduroy (vertical wales 0.025 face sizes) or checks (0.08 face sizes)."""
    if kind == "stripes":
        return 1 + 0.25 * (np.sin(2 * np.pi * xx / (0.05 * face)) > 0.6)
    if kind == "ribs":
        return 1 + 0.08 * np.sin(2 * np.pi * xx / (0.012 * face))
    if kind == "slant":
        across = xx * np.cos(np.deg2rad(20)) + yy * np.sin(np.deg2rad(20))
        return 1 + 0.5 * (np.sin(2 * np.pi * across / (0.03 * face)) > 0.8)
    if kind == "cord":
        return 1 - 0.15 * np.abs(np.sin(np.pi * xx / (0.025 * face)))
    if kind == "check":
        cell = lambda v: np.sin(2 * np.pi * v / (0.08 * face)) > 0.3  # noqa: E731
        return 1 + 0.2 * cell(xx) + 0.2 * cell(yy)
    return np.ones_like(xx, float)


def _shirt(image: np.ndarray, lm, colour, rng, pattern: str = "plain") -> np.ndarray:
    """A shirt from 0.12 face sizes below the chin down, with soft folds, a fine weave and a pattern."""
    h, w = image.shape[:2]
    chin = lm.points[IBUG68[8], :2]
    face = lm.face_size
    yy, xx = np.indices((h, w))
    neck = np.abs(xx - chin[0]) < 0.22 * face
    top = chin[1] + np.where(neck, 0.12, 0.02) * face + 0.002 * (xx - chin[0]) ** 2 / face
    cloth = yy > top
    folds = 1 + 0.06 * np.sin(xx / (0.05 * face) + 0.7 * np.sin(yy / (0.2 * face)))
    folds = folds * _pattern(pattern, xx, yy, face)
    weave = rng.normal(0, 0.01, (h, w))
    shirt = np.clip(np.asarray(colour)[None, None] * folds[..., None] + weave[..., None], 0, 1)
    out = image.copy()
    out[cloth] = shirt[cloth]
    return out


def _long_strands(lm, zones, rng, n: int = 700, depth: float = 0.55) -> list[np.ndarray]:
    """Polylines from chin roots down to a tapering silhouette ``depth`` face sizes below the chin."""
    pts = lm.points[:, :2]
    face = lm.face_size
    chin = pts[IBUG68[8]]
    lip = pts[IBUG68[57], 1]
    half = 0.5 * float(np.linalg.norm(pts[IBUG68[4]] - pts[IBUG68[12]]))
    ys, xs = np.nonzero(zones.label == BEARD)
    ok = (ys > lip + 0.03 * face) & (np.abs(xs - chin[0]) < half)
    pick = rng.choice(int(ok.sum()), n)
    root = np.column_stack([xs[ok][pick], ys[ok][pick]]).astype(float)
    bottom = chin[1] + depth * face * rng.uniform(0.75, 1.0, n)
    out = []
    for (x0, y0), yb in zip(root, bottom):
        t = np.linspace(0, 1, 40)
        y = y0 + (yb - y0) * t
        frac = np.clip((y - chin[1]) / (depth * face), 0, 1)
        x_edge = (x0 - chin[0]) * (1 - 0.6 * frac)
        x = chin[0] + x_edge + 0.01 * face * np.sin(2 * np.pi * (1.5 * t + rng.uniform()))
        out.append(np.column_stack([x, y]))
    return out


def scene(lm, masks, surface, spec, seed: int):
    """The rendered photo, the drawn long beard's coverage (None for short scenes)."""
    name, long_col, short_col, shirt, pattern, depth = (*spec, "plain", 0.55)[:6]
    rng = np.random.default_rng(seed)
    bare = face_hair_scene(lm, masks, surface.normals, np.random.default_rng(seed), bald=True).image
    short = face_hair_scene(lm, masks, surface.normals, np.random.default_rng(seed), n_beard=500, colour=short_col)
    image = _shirt(bare, lm, shirt, rng, pattern)
    image = image + (short.image - bare)
    if long_col is None:
        return np.clip(image, 0, 1).astype(np.float32), None
    zones = hair_zones(lm, masks, detect_glasses=False)
    lines = _long_strands(lm, zones, rng, depth=depth)
    cols = np.clip(np.asarray(long_col) * rng.uniform(0.85, 1.15, (len(lines), 1)), 0, 1)
    image, cover, _ = draw_strands(np.clip(image, 0, 1).astype(np.float32), lines, np.full(len(lines), 1.3), cols)
    return image, cover


def score(res, lm, masks, cover) -> dict:
    face = lm.face_size
    zones = hair_zones(lm, masks, detect_glasses=False)
    chin_x = int(round(lm.points[IBUG68[8], 0]))
    col = zones.label[:, max(chin_x - 3, 0):chin_x + 4] == BEARD
    edge = float(np.nonzero(col.any(axis=1))[0].max())
    s = res.strands
    pts = s.points[np.repeat(np.isin(s.region, (0, 1)), s.counts), :2]
    below = pts[pts[:, 1] > edge]
    row = {"strands": int(s.n_strands), "hanging_strands": int(res.counts.get("beard_added", 0)),
           "points_below_edge": int(np.sum(pts[:, 1] > edge + 0.03 * face))}
    if cover is None:
        return row
    h, w = cover.shape
    drawn = cover > 0.3
    r = max(1, int(round(0.01 * face)))
    sil = cv2.dilate(cv2.morphologyEx(drawn.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8)),
                     cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))).astype(bool)
    drawn_rows = np.nonzero(drawn)[0]
    true_reach = float(np.percentile(drawn_rows, 98) - edge)
    reach = float(np.percentile(pts[:, 1], 98) - edge) if pts.size else 0.0
    ij = np.clip(np.round(below).astype(int), 0, [w - 1, h - 1])
    near = np.zeros((h, w), np.uint8)
    near[ij[:, 1], ij[:, 0]] = 1
    near = cv2.dilate(near, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))).astype(bool)
    hanging = sil & (np.arange(h)[:, None] > edge)
    row.update({"area_recall": float((near & hanging).sum() / max(hanging.sum(), 1)),"true_reach_face": true_reach / face, "reach_face": reach / face,
                "length_recall": float(np.clip(reach / true_reach, 0, None)),
                "precision": float(sil[ij[:, 1], ij[:, 0]].mean()) if len(ij) else float("nan")})
    return row


def run(photo: str, seed: int, sheet: str | None = None, held_out: bool = True) -> dict:
    """Every scene on photo ``photo``'s geometry; the held-out scenes (``HELD_OUT``) scored apart."""
    lm, masks, surface = geometry(photo)
    out, tile_rows = {"photo": photo}, []
    for key, specs in (("", SCENES), ("held_out", HELD_OUT if held_out else ())):
        if not specs:
            continue
        rows, tiles = [], []
        for spec in specs:
            image, cover = scene(lm, masks, surface, spec, seed)
            c0 = time.process_time()
            res = grow_hair(Photo(image), lm, masks, surface, rng=np.random.default_rng(seed),
                            options=HairOptions(detect_glasses=False))
            rows.append({"scene": spec[0], "cpu_seconds": time.process_time() - c0, **score(res, lm, masks, cover)})
            tiles.append(_tile(image, res, lm, spec[0]))
        part = _summary(rows)
        out.update(part) if not key else out.update({key: part})
        tile_rows.append(np.concatenate(tiles, axis=1))
    if sheet:
        wide = max(t.shape[1] for t in tile_rows)
        cv2.imwrite(sheet, np.concatenate([np.pad(t, ((0, 0), (0, wide - t.shape[1]), (0, 0))) for t in tile_rows]))
    return out


def _summary(rows: list[dict]) -> dict:
    long_rows = [r for r in rows if "length_recall" in r]
    return {"rows": rows,
            "length_recall_min": min(r["length_recall"] for r in long_rows),
            # A scene with no strand point below the zone has no precision to count.
            "precision_min": min((r["precision"] for r in long_rows if np.isfinite(r["precision"])),
                                 default=float("nan")),
            "short_points_below": sum(r["points_below_edge"] for r in rows if "length_recall" not in r),
            "targets": {"length_recall": 0.8, "precision": 0.9, "short_points_below": 0}}


def _tile(image, res, lm, title) -> np.ndarray:
    """The render's lower face with the grown strands (red: added), 360 px wide, BGR."""
    pts = lm.points[:, :2]
    face = lm.face_size
    x0 = int(max(pts[:, 0].min() - 0.2 * face, 0))
    y0 = int(max(pts[IBUG68[30], 1], 0))
    crop = slice(y0, None), slice(x0, int(min(pts[:, 0].max() + 0.2 * face, image.shape[1])))
    canvas = (np.clip(image, 0, 1) * 255).astype(np.uint8)[..., ::-1].copy()
    s = res.strands
    for p, added in zip(np.split(s.points[:, :2], np.cumsum(s.counts)[:-1]) if s.n_strands else [],
                        res.strand_set.added if s.n_strands else []):
        cv2.polylines(canvas, [np.round(p).astype(np.int32)], False, (0, 0, 255) if added else (0, 255, 0), 1)
    tile = canvas[crop]
    tile = cv2.resize(tile, (360, int(tile.shape[0] * 360 / tile.shape[1])))
    tile = cv2.resize(tile, (360, 520)) if tile.shape[0] != 520 else tile
    cv2.putText(tile, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1)
    return tile


def report(res: dict) -> None:
    for part, title in ((res, "scenes"), (res.get("held_out"), "held-out scenes")):
        if part is not None:
            _report_part(part, title)


def _report_part(res: dict, title: str) -> None:
    print(f"{title + ' (' + res.get('photo', '') + ')' if res.get('photo') else title}")
    print(f"{'scene':34s} {'reach/true (face)':>18s} {'len recall':>10s} {'precision':>9s} {'area rec':>8s} "
          f"{'pts below':>9s} "
          f"{'strands':>7s} {'CPU s':>6s}")
    for r in res["rows"]:
        reach = f"{r['reach_face']:.3f}/{r['true_reach_face']:.3f}" if "reach_face" in r else "-"
        print(f"{r['scene']:34s} {reach:>18s} {r.get('length_recall', float('nan')):10.3f} "
              f"{r.get('precision', float('nan')):9.3f} {r.get('area_recall', float('nan')):8.3f} "
              f"{r['points_below_edge']:9d} {r['strands']:7d} "
              f"{r['cpu_seconds']:6.2f}")
    print(f"long beards: length recall min {res['length_recall_min']:.3f} (target >= 0.8): "
          f"{'met' if res['length_recall_min'] >= 0.8 else 'NOT met'}; precision min {res['precision_min']:.3f} "
          f"(target >= 0.9): {'met' if res['precision_min'] >= 0.9 else 'NOT met'}")
    print(f"short beards: strand points below the zone {res['short_points_below']} (target 0): "
          f"{'met' if res['short_points_below'] == 0 else 'NOT met'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--photo", default="028")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sheet", default="hair_long_beard.png")
    ap.add_argument("--no-held-out", action="store_true", help="skip the held-out scenes")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"skipped: {DATA} is absent (the shared test data)")
        return 0
    res = run(args.photo, args.seed, args.sheet, held_out=not args.no_held_out)
    report(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
