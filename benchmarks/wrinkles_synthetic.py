"""Wrinkle recovery on synthetic ICT-FaceKit faces with known furrows (thesis Table 2.1 columns).

Each scene: an ICT face (neutral or a random identity, N(0, 1) over all 100 modes) placed in a
square photo (1, 2 or 4 MP), ten furrows planted (forehead lines, crow's feet, nasolabial folds, a
scar), rendered supersampled with a textured skin albedo under an SH light plus sensor noise. The
stage gets the *furrow-free* surface, the masks and the light fitted by :func:`lifelike.lighting.fit_lighting`.

Columns (mm are face millimetres; "wri" = the true furrows' valleys and rims):
eps3D_tot / eps3D_wri (mean |z error|, mm) coarse -> ours, E(d)_tot / E(d)_wri (Eq. (2.10) mean,
same albedo for coarse and ours), nW / true count, recall and precision of the detection (a true
furrow is found when more than half of its centre line lies within max(2 width, 1.5 mm) of detected
wrinkle pixels; a detected wrinkle is correct when more than half of its pixels lie on a true
furrow's zone grown by that tolerance), median relative depth error over all true furrows (an
unfound furrow counts with its full error), RMS relief invented on furrow-free skin (mm), seconds.

``free_to_furrow_rms`` is that relief over the RMS of the true furrows' depth on their pixels.

The stage runs as the pipeline runs it: the landmark oval's pass, then the forehead's own
(:mod:`lifelike.detail.forehead`; ``--no-forehead``: the oval's alone); the scenes end at the landmark
oval, so the forehead pass works there on the oval's forehead. ``--free-faces N`` adds N wrinkle-free
ICT faces (random identity, light and albedo) run through the pipeline's own surfaces, which reach the
hairline: the relief invented there, as a fraction of the planted furrows' RMS depth.

Run: ``python benchmarks/wrinkles_synthetic.py [--quick | --full] [--methods residual,intrinsic] [--free-faces N]
[--no-forehead] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi

from lifelike.detail import METHODS, recover_detail
from lifelike.detail.forehead import forehead_zone, recover_forehead
from lifelike.detail._shading import gradients_from_normals, photometric_energy, shade_gradients
from lifelike.testing.detail import ict_detail_scene, portrait_lights
from lifelike.lighting import fit_lighting
from lifelike.testing.faces import load_ict, sample_identity

from _common import ICT_NPZ as DATA  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)


def scene_list(mode: str):
    lights = list(portrait_lights())
    if mode == "quick":
        return [("neutral", 1000, "key_left"), ("identity1", 1000, "key_right")]
    if mode == "full":
        return [(f, s, l) for f in ("neutral", "identity1", "identity2") for s in (1000, 1414, 2000) for l in lights]
    return ([("neutral", 1000, l) for l in lights] + [("identity1", 1000, "key_left"), ("identity2", 1000, "key_right")]
            + [("neutral", 1414, "key_left"), ("neutral", 2000, "key_left")])


def evaluate(scene, result, mm: float) -> dict:
    dz, lab, mask = scene.dz, scene.labels, scene.surface.mask
    wri = lab >= 0
    est = result.displacement
    p0, q0 = gradients_from_normals(scene.surface.normals)
    s_coarse = shade_gradients(p0, q0, scene.lighting.coefficients)
    s_ours = shade_gradients(*gradients_from_normals(result.normals), scene.lighting.coefficients)
    rho = result.albedo.astype(float)
    tol = np.array([max(2 * f.width, 1.5 * mm) for f in scene.furrows])
    detected = np.zeros(mask.shape, bool)
    for w in result.wrinkles:
        detected[w.pixels[:, 1], w.pixels[:, 0]] = True
    dist_det = ndi.distance_transform_edt(~detected) if detected.any() else np.full(mask.shape, np.inf)
    found, depth_err = [], []
    for k, f in enumerate(scene.furrows):
        pts = np.round(f.points).astype(int)
        pts = pts[(pts[:, 0] >= 0) & (pts[:, 1] >= 0) & (pts[:, 0] < mask.shape[1]) & (pts[:, 1] < mask.shape[0])]
        inside = pts[mask[pts[:, 1], pts[:, 0]]]
        if len(inside) == 0:
            continue
        found.append(np.mean(dist_det[inside[:, 1], inside[:, 0]] <= tol[k]) > 0.5)
        mid = inside[len(inside) // 5: max(len(inside) * 4 // 5, len(inside) // 5 + 1)]
        truth = np.median(dz[mid[:, 1], mid[:, 0]])
        rec = np.median(est[mid[:, 1], mid[:, 0]])
        depth_err.append(abs(rec - truth) / max(truth, 1e-9))
    zone = np.zeros(mask.shape, bool)
    dist_true, (ri, ci) = ndi.distance_transform_edt(~wri, return_indices=True)
    zone = wri | (dist_true <= tol.max())
    correct = [np.mean(zone[w.pixels[:, 1], w.pixels[:, 0]]) > 0.5 for w in result.wrinkles]
    free = mask & ~zone
    return {
        "eps3D_tot_coarse": float(np.mean(np.abs(dz[mask]))) / mm, "eps3D_tot": float(np.mean(np.abs(dz - est)[mask])) / mm,
        "eps3D_wri_coarse": float(np.mean(np.abs(dz[wri]))) / mm, "eps3D_wri": float(np.mean(np.abs(dz - est)[wri])) / mm,
        "E_tot_coarse": photometric_energy(scene.image, rho, s_coarse, mask), "E_tot": photometric_energy(scene.image, rho, s_ours, mask),
        "E_wri_coarse": photometric_energy(scene.image, rho, s_coarse, wri), "E_wri": photometric_energy(scene.image, rho, s_ours, wri),
        "nW": result.n_wrinkles, "n_true": len(scene.furrows), "dropped_under_3px": result.n_dropped,
        "recall": float(np.mean(found)) if found else 0.0,
        "precision": float(np.mean(correct)) if correct else 0.0,
        "median_depth_err": float(np.median(depth_err)) if depth_err else float("nan"),
        "relief_free_rms_mm": float(np.sqrt(np.mean(est[free] ** 2))) / mm,
        # relief invented on furrow-free skin as a fraction of the true furrows' RMS (target <= 0.15)
        "free_to_furrow_rms": float(np.sqrt(np.mean(est[free] ** 2)) / max(np.sqrt(np.mean(dz[wri] ** 2)), 1e-12)),
        "seconds": result.seconds,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="two 1 MP scenes")
    g.add_argument("--full", action="store_true", help="3 faces x 3 sizes x 3 lights")
    ap.add_argument("--json", type=Path, help="write the rows and medians here")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated detail methods")
    ap.add_argument("--no-forehead", action="store_true", help="the landmark oval's pass alone, as before the forehead pass")
    ap.add_argument("--free-faces", type=int, default=0,
                    help="also N wrinkle-free ICT faces through the pipeline's surfaces (relief invented there)")
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    if not DATA.exists():
        print(f"skipped: {DATA} is absent (the shared ICT-FaceKit data)", file=sys.stderr)
        return 0
    model = load_ict(DATA)
    lights = portrait_lights()
    faces = {"neutral": model.neutral, "identity1": sample_identity(model, np.random.default_rng(1)),
             "identity2": sample_identity(model, np.random.default_rng(2))}
    rows = []
    mode = "quick" if args.quick else ("full" if args.full else "default")
    for i, (face, size, light) in enumerate(scene_list(mode)):
        t0 = time.perf_counter()
        scene = ict_detail_scene(model, faces[face], size, lights[light], np.random.default_rng(100 + i))
        lighting = fit_lighting(scene.image, scene.surface.normals, scene.surface.mask)
        scene = scene.__class__(**{**scene.__dict__})  # frozen; keep the fitted light beside it
        object.__setattr__(scene, "lighting", lighting)
        build = time.perf_counter() - t0
        for method in methods:
            c0 = time.process_time()
            oval = result = recover_detail(scene.image, scene.surface, lighting, scene.masks, method=method)
            if not args.no_forehead:  # as the pipeline: the forehead's own pass (the scene ends at the oval)
                result = recover_forehead(scene.image, scene.surface, oval, scene.surface, lighting, scene.masks,
                                          method=method)
            changed = result.displacement != oval.displacement
            row = {"face": face, "MP": round(size * size / 1e6, 1), "light": light, "method": method,
                   **evaluate(scene, result, scene.px_per_mm), "cpu_s": time.process_time() - c0,
                   "nW_forehead": result.n_wrinkles - oval.n_wrinkles, "changed_px": int(changed.sum()),
                   "changed_below_forehead": int(np.sum(changed & ~forehead_zone(scene.masks)))}
            rows.append(row)
            print(f"  {face:9s} {row['MP']:.0f}MP {light:10s} {method:8s} eps_wri {row['eps3D_wri_coarse']:.3f}->{row['eps3D_wri']:.3f} "
                  f"E_wri {row['E_wri_coarse']:.2e}->{row['E_wri']:.2e} nW {row['nW']:3d}/{row['n_true']} "
                  f"R {row['recall']:.2f} P {row['precision']:.2f} dErr {row['median_depth_err']:.2f} "
                  f"free {row['relief_free_rms_mm']:.4f} {row['seconds']:.1f}s (scene {build:.1f}s)", file=sys.stderr, flush=True)
    print_table(rows)
    free = []
    if args.free_faces:
        furrow_rms = float(np.median([r["relief_free_rms_mm"] / max(r["free_to_furrow_rms"], 1e-12) for r in rows
                                      if r["free_to_furrow_rms"] > 0]))
        rng = np.random.default_rng(7)
        for _ in range(args.free_faces):
            free.append(free_face(model, rng, 1000, furrow_rms))
            print("  free face " + " ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                             for k, v in free[-1].items()), file=sys.stderr, flush=True)
        print(f"furrow-free faces ({len(free)}, furrows' RMS {furrow_rms:.3f} mm): invented relief median "
              f"{np.median([f['free_to_furrow_rms'] for f in free]):.1%} of it over the face "
              f"(max {max(f['free_to_furrow_rms'] for f in free):.1%}), on the forehead "
              f"{np.median([f['forehead_to_furrow_rms'] for f in free]):.1%} (max "
              f"{max(f['forehead_to_furrow_rms'] for f in free):.1%})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows, "median": medians(rows), "free_faces": free}, indent=1))
    return 0


def free_face(model, rng, size: int, furrow_rms_mm: float) -> dict:
    """A wrinkle-free ICT face (a random identity, light and textured albedo, as ``head_wrap.py``
    renders them) through the pipeline's own surfaces (landmarks, the oval's and the face's up to
    the hairline) and detail stage: the relief it invents, over the face and on the forehead, for the
    oval's pass alone and with the forehead's (as a fraction of ``furrow_rms_mm``, the planted
    furrows' RMS depth)."""
    from lifelike.detail import recover_face
    from lifelike.detail.detect import px_per_mm
    from lifelike.face.coarse import face_surfaces
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.io.images import photo_from_array
    from lifelike.render.sh import directional_light
    from lifelike.testing.faces import render_face, sample_identity, skin_albedo, to_image_space
    from lifelike.types import Mesh

    vertices, _ = to_image_space(sample_identity(model, rng), size, size, reference=np.arange(model.face_vertices))
    render = render_face(Mesh(vertices, model.triangles), size, size,
                         directional_light(rng.normal([0, 0, -1], 0.3), ambient=0.35), skin_albedo(size, size, rng))
    photo = photo_from_array(render.image)
    landmarks = detect_landmarks(photo)
    masks = face_masks(landmarks, (size, size))
    oval_surface, face = face_surfaces(photo.pixels, landmarks, masks)
    lighting = fit_lighting(photo.pixels, oval_surface.normals, oval_surface.mask)
    c0 = time.process_time()
    oval, merged = recover_face(photo.pixels, oval_surface, face, lighting, masks)
    mm = px_per_mm(masks)
    zone = forehead_zone(masks) & face.mask

    def rms(dz, where):
        return float(np.sqrt(np.mean(dz[where] ** 2))) / mm if where.any() else 0.0

    return {"size": size, "new_px": int((face.mask & ~oval_surface.mask).sum()), "nW_oval": oval.n_wrinkles,
            "nW": merged.n_wrinkles, "relief_rms_mm_oval": rms(oval.displacement, oval_surface.mask),
            "relief_rms_mm": rms(merged.displacement, face.mask),
            "forehead_rms_mm_oval": rms(oval.displacement, zone), "forehead_rms_mm": rms(merged.displacement, zone),
            "forehead_max_mm": float(merged.displacement[zone].max()) / mm if zone.any() else 0.0,
            "free_to_furrow_rms": rms(merged.displacement, face.mask) / furrow_rms_mm,
            "forehead_to_furrow_rms": rms(merged.displacement, zone) / furrow_rms_mm,
            "cpu_s": time.process_time() - c0}


def medians(rows) -> dict:
    out = {}
    for method in dict.fromkeys(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == method]
        keys = [k for k, v in sel[0].items() if isinstance(v, (int, float)) and k != "MP"] if sel else []
        med = {k: float(np.median([r[k] for r in sel])) for k in keys}
        med["eps3D_wri_reduction"] = 1 - med["eps3D_wri"] / med["eps3D_wri_coarse"]
        med["E_wri_reduction"] = 1 - med["E_wri"] / med["E_wri_coarse"]
        out[method] = med
    return out


def print_table(rows) -> None:
    cols = ["face", "MP", "light", "method", "eps3D_tot_coarse", "eps3D_tot", "eps3D_wri_coarse", "eps3D_wri",
            "E_tot_coarse", "E_tot", "E_wri_coarse", "E_wri", "nW", "n_true", "recall", "precision",
            "median_depth_err", "relief_free_rms_mm", "free_to_furrow_rms", "nW_forehead", "changed_px",
            "changed_below_forehead", "seconds", "cpu_s"]
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    print()
    for method, med in medians(rows).items():
        print(f"median {method}: eps3D_wri -{med['eps3D_wri_reduction']:.1%}, E_wri -{med['E_wri_reduction']:.1%}, "
              f"recall {med['recall']:.2f}, precision {med['precision']:.2f}, depth err {med['median_depth_err']:.1%}, "
              f"free relief {med['relief_free_rms_mm']:.4f} mm ({med['free_to_furrow_rms']:.1%} of the furrows' RMS), "
              f"{med['seconds']:.2f} s")


if __name__ == "__main__":
    raise SystemExit(main())
