"""Wrinkle recovery on real photos (the thesis's Table 2.2 columns) and what a person sees of it.

Every shared photo whose labels (``photos/labels.jsonl``) say ``frontal`` or ``three-quarter``, and
the astronaut (scikit-image), at native size (``--scale 2`` adds 2x bicubic copies), with the hair
stage's mask H as in the pipeline (``--no-hair``: without). Per photo and method: nW, E(d)_tot and
E(d)_wri of the coarse surface and the detailed one (Eq. (2.10) as a mean, each method's own albedo
for both), the stage's seconds (wall and this process's CPU), and a glasses check: on photos labelled
with glasses, the recovered valleys that lie along a frame are counted as ``frame_ridges``: most of
their pixels within a zone wider than the one the stage occludes (:func:`lifelike.detail.detect.frame_ring`
grown to 30 mm around the eyes, carried 15 mm up and 25 mm down, ``CHECK_ZONE``) and longer than half an
eye's width; ``ring_relief_mm`` is the largest relief in that zone. (The zone used to be the stage's own
ring, which it occludes whenever it finds frames, so the count could not see a frame beyond it.) The
``overlays/<photo>.png`` pictures show, per photo labelled with glasses, the frames found (red), the occluded zone (blue), the relief
(yellow) and the centre lines (green); look at them and at the contact sheet too.

The stage runs as the pipeline runs it: the landmark oval's pass, then the forehead's own on the face
surface carried up to the hairline (:mod:`lifelike.detail.forehead`; ``--no-forehead``: the oval alone,
as before). Each row also holds the oval's pass alone (``E_wri_reduction_oval``, ``cpu_oval_s``), what the
forehead pass added (``nW_forehead``, ``forehead_line_mm``) and the pixels below the forehead whose relief
it changed (``changed_below_forehead``, 0 by design); the summary gives odd and even photo numbers apart.

Pictures go to ``--out`` (default ``benchmarks/results/wrinkles``): ``contact_sheet.png`` (per photo:
the photo, the coarse and the detailed surface shaded grey under the same fitted light, default
method), the wrinkle picture (Fig. 2.2) of 028 and 050, 028's front and side renders of the
coarse and detailed *geometry*, and the same geometry lit from above, grazing (``028_geometry_grazing.png``).

Run: ``python benchmarks/wrinkles_real.py [--photos 028,050] [--scale 2] [--no-hair] [--no-forehead] [--json PATH]
[--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage as ndi

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import PHOTOS, median, print_table, write_json  # noqa: E402

from lifelike.detail import METHODS, detect, recover_detail  # noqa: E402
from lifelike.detail._shading import gradients_from_normals, shade_gradients  # noqa: E402
from lifelike.detail.maps import render_views, wrinkle_picture  # noqa: E402
from lifelike.detail.forehead import forehead_zone, recover_forehead  # noqa: E402
from lifelike.face.coarse import extended_surface, pixel_surface  # noqa: E402
from lifelike.face.glasses import detect_glasses  # noqa: E402
from lifelike.face.landmarks import detect_landmarks  # noqa: E402
from lifelike.face.regions import face_masks, skin_beyond_oval  # noqa: E402
from lifelike.io.images import load_photo, photo_from_array  # noqa: E402
from lifelike.lighting import fit_lighting  # noqa: E402

POSES = ("frontal", "three-quarter")


def labelled_photos(names: list[str] | None) -> list[tuple[str, dict]]:
    """(name, labels) of the shared photos whose pose is frontal or three-quarter, in file order."""
    path = PHOTOS / "labels.jsonl"
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                lab = json.loads(line)
                name = Path(lab["photo"]).stem
                if lab.get("pose") in POSES and (PHOTOS / lab["photo"]).exists() and (not names or name in names):
                    out.append((name, lab))
    if not names or "astronaut" in names:
        out.append(("astronaut", {"glasses": "none", "facial_hair": "none", "pose": "frontal"}))
    return out


def load(name: str):
    if name == "astronaut":
        import skimage.data

        return photo_from_array(skimage.data.astronaut())
    return load_photo(PHOTOS / f"{name}.jpg")


#: The zone the frame check looks in (keywords of :func:`lifelike.detail.detect.frame_ring`): wider than
#: the one the stage occludes, so that a frame piece beyond it is counted.
CHECK_ZONE = {"outer_mm": 30.0, "rise_mm": 15.0, "drop_mm": 25.0}


def frame_ridges(result, masks) -> tuple[int, float]:
    """Valleys along the frames (count, in ``CHECK_ZONE``) and the largest relief there (mm)."""
    ring = detect.frame_ring(masks, **CHECK_ZONE)
    lab, n = ndi.label(masks.eyes)
    eye_w = np.median([sl[1].stop - sl[1].start for sl in ndi.find_objects(lab)]) if n else 1.0
    count = 0
    for w in result.wrinkles:
        px = w.pixels
        inside = ring[px[:, 1], px[:, 0]].mean()
        if inside >= 0.6 and np.hypot(*np.ptp(px, axis=0)) >= 0.5 * eye_w:
            count += 1
    mm = detect.px_per_mm(masks)
    relief = float(np.abs(result.displacement[ring]).max() / mm) if ring.any() else 0.0
    return count, relief


def overlay(photo, result, masks, frames, crop) -> np.ndarray:
    """The photo with the frames found (red), the occluded zone (blue), relief over 0.05 mm (yellow)
    and the wrinkles' centre lines (green)."""
    img = np.array(photo.pixels, np.float64)
    occluded = detect.occluders(frames, masks, photo.pixels)
    for where, colour, alpha in ((occluded, (0, 0, 1.0), 0.4), (frames, (1.0, 0, 0), 0.6),
                                 (np.abs(result.displacement) > 0.05 * detect.px_per_mm(masks), (1.0, 1.0, 0), 0.5)):
        img[where] = (1 - alpha) * img[where] + alpha * np.array(colour)
    for w in result.wrinkles:
        img[w.pixels[:, 1], w.pixels[:, 0]] = (0, 1.0, 0)
    return img[crop]


def grey_shading(normals, coef, mask) -> np.ndarray:
    p, q = gradients_from_normals(normals)
    s = shade_gradients(p, q, coef).mean(axis=2)
    s = s / max(float(np.percentile(s[mask], 99)), 1e-6)
    return np.where(mask, np.clip(s, 0, 1), 1.0)


def save(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor((np.clip(rgb, 0, 1) * 255).astype(np.uint8) if rgb.dtype != np.uint8 else rgb,
                                        cv2.COLOR_RGB2BGR))


def contact_sheet(tiles: list, path: Path, tile: int = 200, per_row: int = 3) -> None:
    """Rows of (photo | coarse | detailed) triples with their names."""
    cells = []
    for name, (photo, coarse, detailed) in tiles:
        trip = []
        for x in (photo, np.repeat(coarse[..., None], 3, 2), np.repeat(detailed[..., None], 3, 2)):
            trip.append(cv2.resize(np.ascontiguousarray(x, dtype=np.float32), (tile, tile), interpolation=cv2.INTER_AREA))
        cell = np.concatenate(trip, axis=1)
        head = np.ones((18, cell.shape[1], 3), np.float32)
        cv2.putText(head, f"{name}: photo | coarse | detailed", (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
        cells.append(np.pad(np.concatenate([head, cell], axis=0), ((0, 4), (0, 6), (0, 0)), constant_values=1.0))
    while len(cells) % per_row:
        cells.append(np.ones_like(cells[0]))
    rows = [np.concatenate(cells[i:i + per_row], axis=1) for i in range(0, len(cells), per_row)]
    save(path, np.concatenate(rows, axis=0))


def square_crop(mask: np.ndarray, mm: float):
    rows, cols = np.nonzero(mask)
    cy, cx = (rows.min() + rows.max()) // 2, (cols.min() + cols.max()) // 2
    half = int(max(np.ptp(rows), np.ptp(cols)) / 2 + 4 * mm)
    return slice(max(cy - half, 0), cy + half), slice(max(cx - half, 0), cx + half)


def _face_stages(photo, landmarks, with_hair: bool, forehead: bool = True):
    """The stages before the detail, as the pipeline runs them: masks, the oval's surface and the
    face's (the oval's carried up to the hairline, ``forehead``), light, H and frames."""
    shape = (photo.height, photo.width)
    masks = face_masks(landmarks, shape)
    surface = pixel_surface(landmarks, masks, shape)
    face = extended_surface(surface, landmarks, masks, skin_beyond_oval(photo.pixels, landmarks, masks)) if forehead \
        else surface
    lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
    hair = None
    if with_hair:  # as the pipeline: H before the detail stage, so beards are not wrinkles
        from lifelike.hair.pipeline import HairOptions, detect_hairs

        hair = detect_hairs(photo.pixels, landmarks, masks, options=HairOptions()).hair_mask(shape)
    frames = detect_glasses(photo.pixels, landmarks).mask  # as the pipeline: the one glasses detector
    return masks, surface, face, lighting, hair, frames


def _forehead_figures(oval, r, masks) -> dict:
    """What the forehead pass added: wrinkles, their centre lines' length (mm), and the pixels below
    the forehead zone whose relief it changed (must be 0)."""
    below = ~forehead_zone(masks)
    added = r.wrinkles[oval.n_wrinkles:]
    mm = detect.px_per_mm(masks)
    return {"nW_forehead": len(added), "forehead_line_mm": float(sum(len(w.pixels) for w in added) * r.working_factor / mm),
            "changed_below_forehead": int(np.sum(r.displacement[below] != oval.displacement[below]))}


def _row(name, factor, photo, method, lab, hair, r, masks, cpu, face_s, forehead: dict) -> dict:
    ridges, ring_relief = frame_ridges(r, masks)
    return {"photo": name, "scale": factor, "size": f"{photo.width}x{photo.height}", "method": method,
            "glasses": lab.get("glasses", "none"), "facial_hair": lab.get("facial_hair", "none"),
            "pose": lab.get("pose"), "hair_mask": hair is not None,
            "nW": r.n_wrinkles, "dropped_under_3px": r.n_dropped, "E_tot_coarse": r.energy_total_coarse,
            "E_tot": r.energy_total, "E_wri_coarse": r.energy_wrinkle_coarse, "E_wri": r.energy_wrinkle,
            "E_wri_reduction": 1 - r.energy_wrinkle / r.energy_wrinkle_coarse if r.n_wrinkles else 0.0,
            "frame_ridges": ridges, "ring_relief_mm": ring_relief,
            "seconds": r.seconds, "cpu_s": cpu, "face_stage_s": face_s, **forehead}


def _pictures(out: Path, name: str, method: str, first: bool, photo, surface, lighting, masks, r, sheet: list,
              frames=None):
    """The contact sheet's tile (first method), the glasses overlay, the wrinkle pictures and the geometry views."""
    if first:
        crop = square_crop(surface.mask, detect.px_per_mm(masks))
        if frames is not None and frames.any():
            save(out / "overlays" / f"{name}.png", overlay(photo, r, masks, frames, crop))
        coef = lighting.coefficients
        sheet.append((name, (photo.pixels[crop], grey_shading(surface.normals, coef, surface.mask)[crop],
                             grey_shading(r.normals, coef, surface.mask)[crop])))
    if name in ("028", "050"):
        save(out / f"{name}_{method}_wrinkles.png", wrinkle_picture(photo.pixels, r))
    if name == "028" and first:
        coarse = render_views(surface.depth, surface)
        detailed = render_views(r.depth, surface)
        save(out / "028_geometry_front_side.png",
             np.concatenate([np.concatenate(coarse, axis=1), np.concatenate(detailed, axis=1)], axis=0))
        # the mesh's geometry lit from above, grazing: the forehead's horizontal lines show most
        graze = [render_views(d, surface, yaws=(0.0,), light_direction=(0.0, -0.9, -0.3))[0]
                 for d in (surface.depth, r.depth)]
        save(out / "028_geometry_grazing.png", np.concatenate(graze, axis=1))


def _summary(rows: list, methods: list) -> dict:
    summary = {}
    for method in methods:
        sel = [r for r in rows if r["method"] == method]
        if not sel:
            continue
        glasses = [r for r in sel if r["glasses"] != "none"]
        summary[method] = {
            "min_E_wri_reduction": min(r["E_wri_reduction"] for r in sel),
            "median_E_wri_reduction": median([r["E_wri_reduction"] for r in sel]),
            "photos_under_10pc": [r["photo"] for r in sel if r["E_wri_reduction"] < 0.10],
            "frame_ridges_on_glasses": int(sum(r["frame_ridges"] for r in glasses)),
            "median_seconds": median([r["seconds"] for r in sel]), "median_cpu_s": median([r["cpu_s"] for r in sel]),
            "max_cpu_s": max(r["cpu_s"] for r in sel),
            "median_cpu_oval_s": median([r["cpu_oval_s"] for r in sel]), "max_cpu_oval_s": max(r["cpu_oval_s"] for r in sel),
            "min_E_wri_reduction_oval": min(r["E_wri_reduction_oval"] for r in sel),
            "median_E_wri_reduction_oval": median([r["E_wri_reduction_oval"] for r in sel]),
            "forehead_wrinkles": int(sum(r["nW_forehead"] for r in sel)),
            "photos_with_forehead_wrinkles": int(sum(r["nW_forehead"] > 0 for r in sel)),
            "max_changed_below_forehead": max(r["changed_below_forehead"] for r in sel)}
        for half, parity in (("odd", 1), ("even", 0)):
            part = [r["E_wri_reduction"] for r in sel if r["photo"].isdigit() and int(r["photo"]) % 2 == parity]
            if part:
                summary[method][f"{half}_min_median"] = (min(part), median(part), len(part))
        s = summary[method]
        print(f"{method}: E_wri reduction min {s['min_E_wri_reduction']:.1%} median {s['median_E_wri_reduction']:.1%}; "
              f"{len(s['photos_under_10pc'])} photos under 10 %; {s['frame_ridges_on_glasses']} frame ridges on "
              f"{len(glasses)} photos with glasses; median {s['median_seconds']:.2f} s wall, {s['median_cpu_s']:.2f} s CPU "
              f"(max {s['max_cpu_s']:.2f}); forehead: {s['forehead_wrinkles']} wrinkles on "
              f"{s['photos_with_forehead_wrinkles']} photos, at most {s['max_changed_below_forehead']} pixels changed below it")
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photos", help="comma-separated names (default: every frontal or three-quarter photo)")
    ap.add_argument("--scale", type=int, choices=(1, 2), default=1, help="2: also 2x bicubic copies")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--json", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "wrinkles")
    ap.add_argument("--no-forehead", action="store_true",
                    help="the landmark oval only (no surface beyond it, no forehead pass), as before the extension")
    ap.add_argument("--no-hair", action="store_true",
                    help="do not give the stage the hair stage's mask H (the pipeline always does)")
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    if not PHOTOS.exists():
        print(f"note: {PHOTOS} is absent; only the astronaut runs", file=sys.stderr)
    rows, sheet = [], []
    for name, lab in labelled_photos(args.photos.split(",") if args.photos else None):
        base = load(name)
        for factor in (1, 2)[: args.scale]:
            photo = base if factor == 1 else photo_from_array(np.clip(cv2.resize(
                base.pixels, (base.width * 2, base.height * 2), interpolation=cv2.INTER_CUBIC), 0, 1))
            t0 = time.perf_counter()
            try:
                landmarks = detect_landmarks(photo)
            except Exception as exc:  # a labelled photo the landmarker cannot read is reported, not fatal
                print(f"  {name}: no face ({type(exc).__name__}: {exc})", file=sys.stderr)
                break
            masks, oval, surface, lighting, hair, frames = _face_stages(photo, landmarks, not args.no_hair,
                                                                         not args.no_forehead)
            face_s = time.perf_counter() - t0
            for method in methods:
                c0 = time.process_time()
                r0 = r = recover_detail(photo.pixels, oval, lighting, masks, hair_mask=hair, method=method,
                                        glasses_mask=frames)
                cpu_oval = time.process_time() - c0
                if not args.no_forehead:  # as the pipeline: the forehead's own pass on the face beyond the oval
                    r = recover_forehead(photo.pixels, oval, r0, surface, lighting, masks, hair_mask=hair,
                                         glasses_mask=frames, method=method)
                row = _row(name, factor, photo, method, lab, hair, r, masks, time.process_time() - c0, face_s,
                           _forehead_figures(r0, r, masks) | {"cpu_oval_s": cpu_oval, "E_wri_reduction_oval": (
                               1 - r0.energy_wrinkle / r0.energy_wrinkle_coarse if r0.n_wrinkles else 0.0)})
                rows.append(row)
                print(f"  {name} x{factor} {method:9s} nW {r.n_wrinkles:4d} E_wri {r.energy_wrinkle_coarse:.3e}->"
                      f"{r.energy_wrinkle:.3e} ({row['E_wri_reduction']:.1%}) ridges {row['frame_ridges']} "
                      f"{r.seconds:.2f}s", file=sys.stderr, flush=True)
                if factor == 1:
                    _pictures(args.out, name, method, method == methods[0], photo, surface, lighting, masks, r, sheet,
                              frames if lab.get("glasses", "none") != "none" else None)
    cols = ["photo", "scale", "method", "glasses", "nW", "E_wri_coarse", "E_wri", "E_wri_reduction",
            "frame_ridges", "ring_relief_mm", "nW_forehead", "forehead_line_mm", "changed_below_forehead",
            "seconds", "cpu_s"]
    print_table("wrinkles on real photos", cols, [[r[c] for c in cols] for r in rows])
    summary = _summary(rows, methods)
    if sheet:
        contact_sheet(sheet, args.out / "contact_sheet.png")
        print(f"contact sheet: {args.out / 'contact_sheet.png'}")
    write_json(str(args.json) if args.json else None, {"rows": rows, "summary": summary})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
