"""Wrinkle recovery on a real head scan: is the recovered detail the scan's own detail?

The Lee Perry-Smith scan (``shared/data/lps``: mesh with UVs, scanned colour map, scanned
tangent-space normal map; CC BY 3.0, "Lee Perry-Smith / I-R Entertainment Ltd.") is rendered with
our own rasteriser (:mod:`lifelike.render`, :mod:`lifelike.render.texture`): the pixel's albedo is the
colour map, its normal the smooth mesh normal bent by the normal map, shaded with second-order SH
(Eq. (2.1)), 8-bit. Lights: ``front``, ``key`` (above and to the side), ``soft`` (a broad SH sky
with fill) and ``grazing`` (nearly in the image plane); 1 MP and 4 MP; yaw 0 and 20 degrees.

The photo path of the pipeline then runs on the render exactly as on a photo: landmarks ->
face masks -> coarse pixel surface -> lighting fit -> the hair stage's mask H -> the detail stage
(``--detail residual`` default and ``thesis`` beside it).

Scores (``r`` = what the stage adds, ``t`` = the scan's own detail; both band-passed alike, a
difference of masked Gaussians of 0.35 and 4 mm, face millimetres from the detected landmarks):

* normals: ``t = bp(n_mapped - n_smooth)``, ``r = bp(n_detailed - n_coarse)`` (x, y components);
  ``corr = <t, r> / (|t| |r|)``, ``err_red = 1 - |t - r| / |t|`` (0 = as good as adding nothing,
  negative = further from the truth than the coarse mesh) over the face minus eyes, brows, lips
  and mouth (the region the stage may change), eroded 2 mm;
* the same on *crease* pixels (the scan's band-passed detail, smoothed 1 mm, in its top 20 %);
* ``smooth_ratio``: RMS of ``r`` over RMS of ``t`` on *smooth* skin (the bottom 40 %): relief
  invented where the scan has little (target <= 1);
* ``full_corr``, ``full_err_red``: the same against ``bp(n_mapped - n_coarse)``, the scan's whole
  surface minus the coarse surface the stage starts from. The normal map holds only what the scan's
  decimated mesh lacks; folds the mesh has (nasolabial, under the eyes) but the landmark surface
  lacks are right to recover and count as error in ``t`` (not a target; it says which error is which);
* depth: the scan's detail gradients ``(p, q)_mapped - (p, q)_smooth`` integrated in image space
  (Frankot-Chellappa), band-passed, against the band-passed displacement ``dz``: ``depth_corr``,
  ``depth_err_red``.

Contact sheet (``--out``, default ``benchmarks/results/wrinkles_scan``): per case render, truth
detail, recovered detail and error (detail drawn as relief under a light from the top left).

Run: ``python benchmarks/wrinkles_scan.py [--quick] [--methods residual,thesis] [--no-hair] [--json PATH] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import SHARED_DATA, median, print_table, write_json  # noqa: E402

from lifelike.detail import METHODS, detect, recover_detail  # noqa: E402
from lifelike.face.coarse import pixel_surface  # noqa: E402
from lifelike.face.landmarks import detect_landmarks  # noqa: E402
from lifelike.face.regions import face_masks  # noqa: E402
from lifelike.io.images import photo_from_array  # noqa: E402
from lifelike.io.gltf import read_glb  # noqa: E402
from lifelike.lighting import fit_lighting  # noqa: E402
from lifelike.render import interpolate, rasterize, sh  # noqa: E402
from lifelike.render.texture import decode_normal_map, perturb_normals, sample, tangent_frames  # noqa: E402

LPS = SHARED_DATA / "lps"
CREDIT = "Lee Perry-Smith / I-R Entertainment Ltd., CC BY 3.0"
BAND_MM = (0.35, 4.0)


def lights() -> dict[str, np.ndarray]:
    """SH coefficients (3, 9) of the four lights (image space: x right, y down, z away from the camera)."""
    d = sh.directional_light
    return {
        "front": d((0.0, 0.0, -1.0), 0.85, ambient=0.12),
        "key": d((0.55, -0.6, -0.58), 0.9, ambient=0.12),
        "soft": 0.45 * d((0.0, -1.0, -0.4), 1.0) + 0.35 * d((-0.3, 0.1, -1.0), 1.0) + d((0, 0, -1), 0.0, ambient=0.3),
        "grazing": d((0.95, -0.15, -0.28), 0.95, ambient=0.1),
    }


class Scan:
    """The scan's mesh, maps and tangent frames (model space: Y up, facing +Z)."""

    def __init__(self):
        mesh = read_glb(LPS / "LeePerrySmith.glb").mesh
        self.vertices, self.triangles, self.uv = mesh.vertices, mesh.triangles, mesh.uv
        self.normals = mesh.normals
        self.tangents, self.sign = tangent_frames(self.vertices, self.triangles, self.uv, self.normals)
        self.colour = cv2.cvtColor(cv2.imread(str(LPS / "color.jpg")), cv2.COLOR_BGR2RGB).astype(np.float64) / 255.0
        self.normal_map = decode_normal_map(cv2.cvtColor(cv2.imread(str(LPS / "normal.jpg")), cv2.COLOR_BGR2RGB))

    def render(self, size: int, yaw_deg: float, coef: np.ndarray, rng: np.random.Generator) -> dict:
        """Image-space render ``size x size``: photo, mapped and smooth normals, coverage."""
        a = np.radians(yaw_deg)
        rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        to_image = np.diag([1.0, -1.0, -1.0]) @ rot  # Y up / +Z toward the viewer -> y down / z away
        # a portrait: the head from its crown to below the chin (3.9 scan units) fills 75 % of the height
        top = self.vertices[:, 1].max()
        scale = 0.75 * size / 3.9
        centre = np.array([size / 2, size / 2 + (top - 2.0) * scale, 0.0])
        screen = (self.vertices @ to_image.T) * scale + centre
        frags = rasterize(screen, self.triangles, size, size, cull_backfaces=True)
        cover = frags.mask
        uv = interpolate(frags, self.uv)
        n_s = interpolate(frags, self.normals @ to_image.T)
        tan = interpolate(frags, self.tangents @ to_image.T)
        sign = np.where(interpolate(frags, self.sign) < 0, -1.0, 1.0)
        n_s = n_s / np.maximum(np.linalg.norm(n_s, axis=-1, keepdims=True), 1e-12)
        n_m = perturb_normals(n_s, tan, sign, sample(self.normal_map, uv))
        albedo = sample(self.colour, uv)
        img = np.where(cover[..., None], albedo * np.clip(sh.shading(n_m, coef), 0.0, None), 0.25)
        img = np.clip(img + rng.normal(0.0, 0.5 / 255, img.shape), 0.0, 1.0)
        img = np.round(img * 255) / 255
        return {"photo": img.astype(np.float32), "n_mapped": n_m, "n_smooth": n_s, "cover": cover}


def masked_blur(a: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    w = mask.astype(np.float64)
    if a.ndim == 3:
        num = cv2.GaussianBlur(a * w[..., None], (0, 0), sigma)
        den = cv2.GaussianBlur(w, (0, 0), sigma)[..., None]
    else:
        num = cv2.GaussianBlur(a * w, (0, 0), sigma)
        den = cv2.GaussianBlur(w, (0, 0), sigma)
    return np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0)


def band(a: np.ndarray, mask: np.ndarray, mm: float) -> np.ndarray:
    """Difference of masked Gaussians (``BAND_MM``): the wrinkle scale, without pixel noise or face shape."""
    return masked_blur(a, mask, BAND_MM[0] * mm) - masked_blur(a, mask, BAND_MM[1] * mm)


def frankot_chellappa(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Depth whose gradients ``(dz/dx, dz/dy)`` are closest to ``(p, q)`` (periodic, least squares)."""
    h, w = p.shape
    P, Q = np.fft.fft2(np.pad(p, ((0, h), (0, w)))), np.fft.fft2(np.pad(q, ((0, h), (0, w))))
    wy = 2 * np.pi * np.fft.fftfreq(2 * h)[:, None]
    wx = 2 * np.pi * np.fft.fftfreq(2 * w)[None, :]
    den = wx**2 + wy**2
    den[0, 0] = 1.0
    Z = (-1j * wx * P - 1j * wy * Q) / den
    Z[0, 0] = 0.0
    return np.real(np.fft.ifft2(Z))[:h, :w]


def gradients(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nz = np.minimum(n[..., 2], -0.05)
    return -n[..., 0] / nz, -n[..., 1] / nz


def scores(t: np.ndarray, r: np.ndarray, region: np.ndarray) -> dict:
    tt, rr = t[region], r[region]
    nt, nr = np.sqrt(np.sum(tt**2)), np.sqrt(np.sum(rr**2))
    corr = float(np.sum(tt * rr) / (nt * nr)) if nt > 0 and nr > 0 else 0.0
    red = float(1.0 - np.sqrt(np.sum((tt - rr) ** 2)) / nt) if nt > 0 else 0.0
    return {"corr": corr, "err_red": red}


def relief_picture(d: np.ndarray, scale: float) -> np.ndarray:
    """Grey relief of a normal change (x, y) lit from the top left."""
    g = 0.5 - (d[..., 0] + d[..., 1]) / np.sqrt(2) * 0.5 / scale
    return np.clip(g, 0, 1)


def prepare(scan: Scan, size: int, yaw: float, coef, use_hair: bool, seed: int) -> dict:
    """Render one case and run the photo path up to the detail stage's inputs; the scan's detail."""
    rng = np.random.default_rng(seed)
    scene = scan.render(size, yaw, coef, rng)
    photo = photo_from_array(scene["photo"])
    shape = (size, size)
    landmarks = detect_landmarks(photo)
    masks = face_masks(landmarks, shape)
    surface = pixel_surface(landmarks, masks, shape)
    lighting = fit_lighting(photo.pixels, surface.normals, surface.mask)
    hair = None
    if use_hair:
        from lifelike.hair.pipeline import HairOptions, detect_hairs

        hair = detect_hairs(photo.pixels, landmarks, masks, options=HairOptions()).hair_mask(shape)
    mm = detect.px_per_mm(masks)
    valid = surface.mask & scene["cover"]
    region = detect.allowed_region(masks) & valid
    region = cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=max(1, int(2 * mm))) > 0
    t = band((scene["n_mapped"] - scene["n_smooth"])[..., :2], valid, mm)
    strength = masked_blur(np.linalg.norm(t, axis=-1), region, mm)
    hi, lo = np.percentile(strength[region], [80, 40])
    pm, qm = gradients(scene["n_mapped"])
    ps, qs = gradients(scene["n_smooth"])
    rows, cols = np.nonzero(valid)
    box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    dz_true = np.zeros(shape)
    dz_true[box] = frankot_chellappa(np.where(valid, pm - ps, 0.0)[box], np.where(valid, qm - qs, 0.0)[box])
    full = band((scene["n_mapped"] - surface.normals)[..., :2], valid, mm)
    return {"photo": photo.pixels, "surface": surface, "t_full": full, "lighting": lighting, "masks": masks, "hair": hair,
            "mm": mm, "valid": valid, "region": region, "crease": region & (strength >= hi),
            "smooth": region & (strength <= lo), "t": t, "zt": band(dz_true, valid, mm)}


def _rms(a: np.ndarray, m: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.atleast_3d(a)[m] ** 2, axis=-1))))


def score_case(case: dict, result) -> dict:
    """The scores of one detail result against the scan's detail (module docstring)."""
    valid, region, smooth, t, zt = (case[k] for k in ("valid", "region", "smooth", "t", "zt"))
    r = band((result.normals - case["surface"].normals)[..., :2], valid, case["mm"])
    zr = band(result.displacement, valid, case["mm"])
    s_all, s_cr, s_z = scores(t, r, region), scores(t, r, case["crease"]), scores(zt, zr, region)
    s_full = scores(case["t_full"], r, region)
    return {"nW": result.n_wrinkles, "corr": s_all["corr"], "err_red": s_all["err_red"],
            "crease_corr": s_cr["corr"], "crease_err_red": s_cr["err_red"],
            "smooth_ratio": _rms(r, smooth) / max(_rms(t, smooth), 1e-12),
            "smooth_depth_ratio": _rms(zr, smooth) / max(_rms(zt, smooth), 1e-12),
            "depth_corr": s_z["corr"], "depth_err_red": s_z["err_red"],
            "full_corr": s_full["corr"], "full_err_red": s_full["err_red"],
            "truth_rms_mm": _rms(zt, region) / case["mm"], "seconds": result.seconds,
            "E_wri_reduction": 1 - result.energy_wrinkle / result.energy_wrinkle_coarse if result.n_wrinkles else 0.0,
            "_r": r}


def evaluate(scan: Scan, size: int, yaw: float, light: str, coef, use_hair: bool, seed: int,
             methods=METHODS) -> tuple[list, list]:
    case = prepare(scan, size, yaw, coef, use_hair, seed)
    region, t = case["region"], case["t"]
    out, pics = [], []
    for method in methods:
        c0 = time.process_time()
        res = recover_detail(case["photo"], case["surface"], case["lighting"], case["masks"], hair_mask=case["hair"],
                             method=method)
        cpu = time.process_time() - c0
        row = {"size": f"{size}px", "yaw": yaw, "light": light, "method": method, **score_case(case, res), "cpu_s": cpu}
        r = row.pop("_r")
        out.append(row)
        print(f"  {size}px yaw {yaw:g} {light:8s} {method:8s} nW {res.n_wrinkles:3d} corr {row['corr']:+.3f} "
              f"err_red {row['err_red']:+.1%} crease {row['crease_corr']:+.3f}/{row['crease_err_red']:+.1%} "
              f"smooth x{row['smooth_ratio']:.2f} depth {row['depth_corr']:+.3f}/{row['depth_err_red']:+.1%} "
              f"{res.seconds:.2f}s", file=sys.stderr, flush=True)
        scale = float(np.percentile(np.linalg.norm(t[region], axis=-1), 99))
        crop = _crop_box(region, case["mm"])
        grey = lambda g: np.repeat(np.where(region, g, 1.0)[..., None], 3, 2)  # noqa: E731
        tiles = [case["photo"].astype(np.float64), grey(relief_picture(t, scale)), grey(relief_picture(r, scale)),
                 grey(np.clip(np.linalg.norm(t - r, axis=-1) / scale, 0, 1))]
        pics.append((f"{size}px yaw {yaw:g} {light} {method}", [x[crop] for x in tiles]))
    return out, pics


def _crop_box(region: np.ndarray, mm: float):
    rows, cols = np.nonzero(region)
    m = int(5 * mm)
    return (slice(max(rows.min() - m, 0), rows.max() + m), slice(max(cols.min() - m, 0), cols.max() + m))


def contact_sheet(pics: list, path: Path, tile: int = 240) -> None:
    lines = []
    for label, tiles in pics:
        row = [cv2.resize(np.ascontiguousarray(x), (tile, int(tile * x.shape[0] / x.shape[1])), interpolation=cv2.INTER_AREA)
               for x in tiles]
        h = max(x.shape[0] for x in row)
        row = np.concatenate([np.pad(x, ((0, h - x.shape[0]), (0, 0), (0, 0)), constant_values=1.0) for x in row], axis=1)
        head = np.ones((22, row.shape[1], 3))
        cv2.putText(head, label + "   (render | scan detail | recovered | error)", (4, 16), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (0, 0, 0), 1, cv2.LINE_AA)
        lines.append(np.concatenate([head, row], axis=0))
    foot = np.ones((22, lines[0].shape[1], 3))
    cv2.putText(foot, "Scan: " + CREDIT, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    sheet = np.concatenate(lines + [foot], axis=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor((np.clip(sheet, 0, 1) * 255).astype(np.uint8), cv2.COLOR_RGB2BGR))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 MP only")
    ap.add_argument("--no-hair", action="store_true", help="do not give the stage the hair stage's mask H")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated detail methods")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "wrinkles_scan")
    args = ap.parse_args(argv)
    if not (LPS / "LeePerrySmith.glb").exists():
        print(f"error: {LPS} is absent; put the scan there", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    scan = Scan()
    rows, pics = [], []
    sizes = (1000,) if args.quick else (1000, 2000)
    methods = args.methods.split(",")
    for size in sizes:
        for yaw in (0.0, 20.0):
            for k, (light, coef) in enumerate(lights().items()):
                r, p = evaluate(scan, size, yaw, light, coef, not args.no_hair, seed=k, methods=methods)
                rows += r
                pics += p
    cols = ["size", "yaw", "light", "method", "nW", "corr", "err_red", "crease_corr", "crease_err_red",
            "smooth_ratio", "smooth_depth_ratio", "depth_corr", "depth_err_red", "full_corr", "full_err_red", "seconds", "cpu_s"]
    print_table("wrinkles on the Lee Perry-Smith scan (" + CREDIT + ")", cols, [[r[c] for c in cols] for r in rows])
    summary = {}
    for method in methods:
        sel = [r for r in rows if r["method"] == method]
        summary[method] = {k: median([r[k] for r in sel]) for k in cols[5:]}
        summary[method]["min_corr"] = min(r["corr"] for r in sel)
        summary[method]["min_err_red"] = min(r["err_red"] for r in sel)
        print(f"{method}: median corr {summary[method]['corr']:.3f} (min {summary[method]['min_corr']:.3f}), "
              f"err_red {summary[method]['err_red']:.1%} (min {summary[method]['min_err_red']:.1%}), "
              f"crease {summary[method]['crease_corr']:.3f}/{summary[method]['crease_err_red']:.1%}, "
              f"smooth x{summary[method]['smooth_ratio']:.2f}, depth {summary[method]['depth_corr']:.3f}/"
              f"{summary[method]['depth_err_red']:.1%}, full {summary[method]['full_corr']:.3f}/"
              f"{summary[method]['full_err_red']:.1%}, {summary[method]['seconds']:.2f} s wall, "
              f"{summary[method]['cpu_s']:.2f} s CPU")
    contact_sheet(pics, args.out / "contact_sheet.png")
    print(f"contact sheet: {args.out / 'contact_sheet.png'}; {time.perf_counter() - t0:.0f} s")
    write_json(args.json, {"credit": CREDIT, "band_mm": BAND_MM, "rows": rows, "summary": summary})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
