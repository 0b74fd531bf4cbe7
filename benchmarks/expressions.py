"""Expression-transfer benchmark (thesis Table 4.2 and Fig. 4.5).

Source: the ICT-FaceKit generic face (face area) as a user template, its 57 shapes + the thesis's 7
mixes (64). Target kinds: ICT identities sampled over all 100 modes (N(0,1), clipped at 3 sigma)
re-meshed as pixel grids at 3 resolutions (no vertex correspondence), a noisy target, a cyclops
(left eye removed, hole closed), and dense meshes of the shared photos. Per kind:

(a) round trip source -> target -> source, Eq. (4.9) after Procrustes, beside the do-nothing
    baseline and the share of motion recovered;
(b) one-way error against the exact ICT answer (ICT kinds), mm and % of face size;
(c) seconds: mapping build and all blendshapes applied;
plus triangle flips and the share of the target's high-frequency relief that survives.

Run: ``python benchmarks/expressions.py [--json PATH] [--sheets DIR] [--full]``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

from lifelike.rig.geometry import face_normals, similarity_procrustes, triangle_flips, vertex_adjacency
from lifelike.rig.landmarks import template_landmarks
from lifelike.rig.remesh import resample_surface
from lifelike.rig.sheet import contact_sheet
from lifelike.rig.templates import Template, template_from_arrays, with_mixes
from lifelike.rig.transfer import ExpressionTransfer
from lifelike.testing.faces import load_ict, sample_identity
from lifelike.types import Mesh

from _common import SHARED_DATA as SHARED  # noqa: E402  ($LIFELIKE_TEST_DATA or ../shared/data)
ICT = SHARED / "ict-facekit" / "ict_facekit_light.npz"
THESIS7 = ("surprise", "kiss", "pain", "angry", "sing", "smile", "sad")


def eq49(result: np.ndarray, truth: np.ndarray) -> float:
    """Eq. (4.9): mean_i |S_STS^i - S_S^i| / |S_S^i| after similarity Procrustes, in %."""
    s, r, t = similarity_procrustes(result, truth)
    aligned = s * result @ r.T + t
    return 100 * float(np.mean(np.linalg.norm(aligned - truth, axis=1) / np.linalg.norm(truth, axis=1)))


def relief_survival(rest: np.ndarray, moved: np.ndarray, adjacency, iterations: int = 10) -> float:
    """1 - |r(moved) - r(rest)| / |r(rest)| with r = v - umbrella-smoothed v (high-frequency relief)."""
    deg = np.asarray(adjacency.sum(axis=1)).ravel()
    deg = np.maximum(deg, 1)

    def relief(v):
        s = v.copy()
        for _ in range(iterations):
            s = 0.5 * s + 0.5 * (adjacency @ s) / deg[:, None]
        return v - s

    r0, r1 = relief(rest), relief(moved)
    return float(1 - np.linalg.norm(r1 - r0) / max(np.linalg.norm(r0), 1e-300))


def vertex_normals(mesh: Mesh) -> np.ndarray:
    """Unit area-weighted vertex normals ``(n, 3)``."""
    fn = face_normals(mesh.vertices, mesh.triangles, unit=False)
    n = np.zeros_like(mesh.vertices)
    for c in range(3):
        np.add.at(n, mesh.triangles[:, c], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def ict_template(model) -> tuple[Template, np.ndarray]:
    nf = model.face_vertices
    faces = model.face_triangles()
    rest = model.neutral[:nf]
    deltas = model.expression_deltas[:, :nf]
    lm = template_landmarks(Mesh(rest, faces))
    tpl = template_from_arrays(rest, faces, list(model.expression_names), deltas, lm, source="ICT-FaceKit generic")
    recipes = json.loads((SHARED / "ict-facekit" / "thesis7_recipes.json").read_text())
    tpl = with_mixes(tpl, {k: v for k, v in recipes.items() if k in THESIS7})
    return tpl, faces


def cut_lips(mesh: Mesh, landmarks68: np.ndarray, tri, bary, width: float = 0.006):
    """The grid without the triangles over the inner-lip line, as the face stage cuts photo meshes
    (``face/regions.py``: a closed mouth's grid would bridge the lips with a curtain).

    Triangles whose centroid lies inside the inner-lip polygon (landmarks 60-67) or within
    ``width`` face sizes of it, in the face's frontal plane, are dropped; unused vertices too.
    """
    from matplotlib.path import Path as Polygon

    from lifelike.rig.regions import face_frame

    frame = face_frame(landmarks68)
    p = (mesh.vertices - frame.origin) @ frame.axes[:2].T
    ring = ((landmarks68 - frame.origin) @ frame.axes[:2].T)[[60, 61, 62, 63, 64, 65, 66, 67, 60]]
    size = float(np.linalg.norm(landmarks68.max(0) - landmarks68.min(0)))
    c = p[mesh.triangles].mean(axis=1)
    a, ab = ring[:-1], ring[1:] - ring[:-1]
    s = np.clip(np.einsum("nkc,kc->nk", c[:, None] - a, ab) / (ab**2).sum(1), 0, 1)
    dist = np.linalg.norm(c[:, None] - (a + s[..., None] * ab), axis=2).min(axis=1)
    keep = (dist > width * size) & ~Polygon(ring).contains_points(c)
    used = np.unique(mesh.triangles[keep])
    index = np.full(mesh.n_vertices, -1, np.int64)
    index[used] = np.arange(used.size)
    return Mesh(mesh.vertices[used], index[mesh.triangles[keep]]), tri[used], bary[used]


def make_targets(model, faces, rng, sizes, photos):
    """(kind, Mesh, exact-correspondence (tri, bary) or None, vertices-with-truth mask, extra)."""
    nf = model.face_vertices
    out = []
    def grid(ident, n, **options):
        mesh, tri, bary = resample_surface(ident, faces, n, **options)
        lm = template_landmarks(mesh)
        return cut_lips(mesh, lm, tri, bary) + (lm,)

    for n in sizes:
        ident = sample_identity(model, rng)[:nf]
        mesh, tri, bary, lm = grid(ident, n)
        out.append((f"ict-{n // 1000}k", mesh, tri, bary, tri >= 0, lm))
    ident = sample_identity(model, rng)[:nf]
    mesh, tri, bary, lm = grid(ident, sizes[1] if len(sizes) > 1 else sizes[0])
    lm_true = ident[model.landmarks68]
    size = float(np.linalg.norm(lm_true.max(0) - lm_true.min(0)))
    noisy = Mesh(mesh.vertices + rng.normal(0, 0.005 * size, mesh.vertices.shape), mesh.triangles)
    # The detector does not see a face in a rendering of the noise, so the landmarks are the clean
    # surface's (as a scanner's landmarking would be done before or despite the noise).
    out.append(("noisy", noisy, tri, bary, tri >= 0, lm))
    eye = ident[model.landmarks68[42:48]]
    radius = 0.9 * float(np.linalg.norm(eye[3] - eye[0]))
    mesh, tri, bary, lm = grid(ident, sizes[1] if len(sizes) > 1 else sizes[0], remove_centre=eye.mean(0),
                               remove_radius=radius)
    out.append(("cyclops", mesh, tri, bary, tri >= 0, lm))
    for path in photos:
        mesh = photo_mesh(path)
        if mesh is not None:
            out.append((f"photo-{path.stem}", mesh[0], None, None, None) + (mesh[1],))
    return out


def photo_mesh(path: Path):
    """Dense pixel-grid face mesh of a shared photo via the face stage (about 50k vertices)."""
    try:
        from lifelike.face.coarse import grid_mesh, pixel_surface
        from lifelike.face.landmarks import detect_landmarks
        from lifelike.face.regions import face_masks
        from lifelike.io.images import load_photo
    except ImportError:
        return None
    photo = load_photo(path)
    lms = detect_landmarks(photo)
    masks = face_masks(lms, (photo.height, photo.width))
    surface = pixel_surface(lms, masks, (photo.height, photo.width))
    stride = max(1, int(round(np.sqrt(surface.mask.sum() / 50_000))))
    return grid_mesh(surface, stride=stride), lms


def run_kind(tpl, kind, mesh, tri, bary, has_truth, target_lm, source_mask, sheets, timing_only=False, repeat=1):
    row = {"kind": kind, "vertices": mesh.n_vertices}
    t0 = time.perf_counter()
    fwd = ExpressionTransfer(tpl, mesh, target_lm)
    row["build_s"] = time.perf_counter() - t0
    times, cpu, linear = [], [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        d_t = fwd.transfer(tpl.deltas)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        t0 = time.perf_counter()
        fwd.apply_linear(tpl.deltas)  # the sparse product alone (Eqs. (4.5)-(4.6))
        linear.append(time.perf_counter() - t0)
    row["apply_s"] = float(np.median(times))
    row["apply_cpu_s"] = float(np.median(cpu))
    row["apply_linear_s"] = float(np.median(linear))
    row["n_shapes"] = len(tpl.names)
    if timing_only:
        return row
    size = fwd.mapping.face_size
    # (b) one-way error against the exact answer
    if tri is not None:
        src_faces = tpl.rest.triangles
        ok = has_truth
        truth = np.einsum("kj,ekjc->ekc", bary[ok], tpl.deltas[:, src_faces[tri[ok]]].astype(np.float64))
        err = np.linalg.norm(d_t[:, ok] - truth, axis=2).mean(axis=1)
        row["oneway_mm_mean"] = 10 * float(err.mean())
        row["oneway_pct_mean"] = 100 * float(err.mean() / size)
        row["oneway_pct_max"] = 100 * float(err.max() / size)
    # (a) round trip back to the source
    back_tpl = template_from_arrays(mesh.vertices, mesh.triangles, tpl.names, d_t, fwd.landmarks, source=kind)
    # Back onto ICT's own mesh without unfolding: its own shapes turn 1122 of its triangles over
    # (eyelids closing over the eyeballs, mouthClose pushing the lips through each other), and
    # relaxing those would remove real motion from the comparison.
    bwd = ExpressionTransfer(back_tpl, tpl.rest, tpl.landmarks, unfold=False)
    d_s = bwd.transfer(d_t)
    # Source vertices the target represents: within 1 % of the face size of its surface (a frontal
    # grid has no inside of the lips, no back of the ears); the cyclops's removed eye is left out.
    on_target = source_mask & (bwd.mapping.distance < 0.01 * bwd.mapping.face_size)
    row["on_target_share"] = 100 * float(on_target.mean())
    # ... and facing the same way as the target surface there: a frontal grid has no inside of
    # the lips, whose vertices touch its lip edges (within 1 %) but look into the mouth.
    _, rot, _ = similarity_procrustes(fwd.landmarks, tpl.landmarks)
    n_grid = face_normals(mesh.vertices, mesh.triangles) @ rot.T
    cos = np.einsum("ij,ij->i", vertex_normals(tpl.rest), n_grid[bwd.mapping.source_triangle])
    cos *= np.sign(np.median(cos[on_target])) if on_target.any() else 1.0  # either winding
    facing = on_target & (cos > 0.5)
    row["facing_share"] = 100 * float(facing.mean())
    rest = tpl.rest.vertices
    e3d, base, rec, rec_on, rec_face, rec_own, per, per_shape = [], [], [], [], [], [], {}, {}
    for k, name in enumerate(tpl.names):
        truth = rest + tpl.deltas[k]
        back = rest + d_s[k]
        e3d.append(eq49(back[source_mask], truth[source_mask]))
        base.append(eq49(rest[source_mask], truth[source_mask]))
        s, r, t = similarity_procrustes(back[source_mask], truth[source_mask])
        err = np.linalg.norm(s * back @ r.T + t - truth, axis=1)
        # The same, with the similarity fitted on the vertices that are measured: fitted on all,
        # it also aligns the 40-65 % the target cannot represent (their round trip is the falloff's
        # extrapolation), and that tilt lands on the measured vertices as error.
        s, r, t = similarity_procrustes(back[on_target], truth[on_target])
        err_own = np.linalg.norm(s * back @ r.T + t - truth, axis=1)
        moved = np.linalg.norm(tpl.deltas[k], axis=1)
        if moved.max() > 1e-3 * size / max(fwd.mapping.scale, 1e-12):  # the pupil shapes move nothing
            rec.append(1 - err[source_mask].mean() / moved[source_mask].mean())
            rec_on.append(1 - err[on_target].mean() / moved[on_target].mean())
            rec_face.append(1 - err[facing].mean() / moved[facing].mean())
            rec_own.append(1 - err_own[on_target].mean() / moved[on_target].mean())
            per_shape[name] = (100 * rec_on[-1], 100 * rec_own[-1])
        if name in THESIS7:
            per[name] = e3d[-1]
    row.update(rt_e3d_mean=float(np.mean(e3d)), rt_nothing_mean=float(np.mean(base)),
               rt_recovered_mean=100 * float(np.mean(rec)), rt_recovered_min=100 * float(np.min(rec)),
               rt_recovered_on_target=100 * float(np.mean(rec_on)),
               rt_recovered_on_target_min=100 * float(np.min(rec_on)),
               rt_recovered_on_target_own=100 * float(np.mean(rec_own)),
               rt_recovered_on_target_own_min=100 * float(np.min(rec_own)),
               rt_recovered_facing=100 * float(np.mean(rec_face)), rt_recovered_facing_min=100 * float(np.min(rec_face)),
               rt_thesis7=per, rt_on_target_per_shape=per_shape)
    adj = vertex_adjacency(mesh.triangles, mesh.n_vertices)
    flips, new_folds, relief = 0, 0, []
    src_flips = 0
    for k in range(len(tpl.names)):
        flips += triangle_flips(mesh.vertices, mesh.vertices + d_t[k], mesh.triangles)
        new_folds += fwd.new_folds(tpl.deltas[k], d_t[k])
        src_flips += triangle_flips(tpl.rest.vertices, tpl.rest.vertices + tpl.deltas[k], tpl.rest.triangles)
        if tpl.names[k] in THESIS7:
            relief.append(relief_survival(mesh.vertices, mesh.vertices + d_t[k], adj))
    # mouthClose is a corrective shape: alone it pushes the lips through each other (it folds 416
    # of ICT's own triangles); it is used over jawOpen, and so it is counted a second time.
    close, jaw = tpl.names.index("mouthClose"), tpl.names.index("jawOpen")
    used = fwd.transfer(tpl.deltas[jaw] + tpl.deltas[close])
    close_alone = triangle_flips(mesh.vertices, mesh.vertices + d_t[close], mesh.triangles)
    flips_used = flips - close_alone + triangle_flips(mesh.vertices, mesh.vertices + used, mesh.triangles)
    row.update(flips=flips, flips_as_used=flips_used, new_folds=new_folds, source_flips=src_flips,
               relief_survival_pct=100 * float(np.mean(relief)))
    if sheets is not None:
        idx = [tpl.names.index(n) for n in THESIS7]
        yup = not kind.startswith("photo")
        contact_sheet(mesh.vertices, mesh.triangles, d_t[idx], THESIS7, sheets / f"sheet_{kind}.png",
                      yup=yup, crop=fwd.landmarks, title=f"ICT expressions on {kind} ({mesh.n_vertices} vertices)")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--sheets", type=Path, help="folder for the contact sheets (default: beside --json)")
    ap.add_argument("--no-photos", action="store_true", help="skip the photo targets")
    ap.add_argument("--quick", action="store_true", help="5k and 20k grids, one photo, one run (about a minute)")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3, help="runs of the blendshape application (median)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if not ICT.is_file():
        print(f"skipped: {ICT} not found (the shared data folder is needed)")
        return 0
    sheets = args.sheets or (args.json.parent if args.json else None)
    if sheets is not None:
        sheets.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    model = load_ict(ICT)
    tpl, faces = ict_template(model)
    source_mask = np.ones(tpl.rest.n_vertices, bool)
    photos = [] if args.no_photos else [SHARED / "photos" / f"{n}.jpg" for n in ("028", "071", "050", "016")]
    sizes = (5_000, 50_000, 200_000)
    if args.quick:
        photos, sizes, args.repeat = photos[:1], (5_000, 20_000), 1
    targets = make_targets(model, faces, rng, sizes, photos)
    if sheets is not None:
        from lifelike.rig.regions import classify_vertices
        from lifelike.rig.sheet import draw_regions

        labels = classify_vertices(tpl.rest.vertices, vertex_adjacency(tpl.rest.triangles, tpl.rest.n_vertices), tpl.landmarks)
        draw_regions(tpl.rest.vertices, labels, tpl.landmarks, sheets / "regions_ict.png")
        try:
            from lifelike.rig.templates import default_template

            anny = default_template("thesis7")
            contact_sheet(anny.rest.vertices, anny.rest.triangles, anny.deltas, anny.names, sheets / "sheet_template.png",
                          yup=True, crop=anny.landmarks, title="the default template (MakeHuman head), thesis 7")
        except Exception as exc:  # noqa: BLE001 - the template is optional here
            print(f"default template sheet skipped: {exc}", file=sys.stderr)
    rows = []
    eye = model.neutral[model.landmarks68[42:48]]
    outside_eye = np.linalg.norm(tpl.rest.vertices - eye.mean(0), axis=1) > 1.3 * np.linalg.norm(eye[3] - eye[0])
    for kind, mesh, tri, bary, truth, *extra in targets:
        lm = extra[0] if extra else template_landmarks(mesh)
        mask = outside_eye if kind == "cyclops" else source_mask
        row = run_kind(tpl, kind, mesh, tri, bary, truth, lm, mask, sheets, repeat=args.repeat)
        rows.append(row)
        print(f"  {kind}: done", file=sys.stderr)
    head = ("kind", "verts", "build s", "apply s", "apply cpu s", "linear s", "rt e3d %", "nothing %", "recov %", "min %",
            "recov on-surf %", "min %", "on-surf own-Procrustes %", "min %", "on-surf share %", "recov facing %", "min %",
            "facing share %", "1way mm", "1way %", "1way max %", "new folds",
            "flips", "flips as used", "src flips", "relief %")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{len(tpl.names)} blendshapes; timings on {os.cpu_count()} CPUs (load average {load:.1f} at the end)")
    print(" | ".join(head))
    for r in rows:
        print(" | ".join([
            r["kind"], str(r["vertices"]), f"{r['build_s']:.2f}", f"{r['apply_s']:.2f}", f"{r['apply_cpu_s']:.2f}",
            f"{r['apply_linear_s']:.2f}",
            f"{r['rt_e3d_mean']:.3f}",
            f"{r['rt_nothing_mean']:.3f}", f"{r['rt_recovered_mean']:.1f}", f"{r['rt_recovered_min']:.1f}",
            f"{r['rt_recovered_on_target']:.1f}", f"{r['rt_recovered_on_target_min']:.1f}",
            f"{r['rt_recovered_on_target_own']:.1f}", f"{r['rt_recovered_on_target_own_min']:.1f}",
            f"{r['on_target_share']:.0f}", f"{r['rt_recovered_facing']:.1f}", f"{r['rt_recovered_facing_min']:.1f}",
            f"{r['facing_share']:.0f}",
            f"{r.get('oneway_mm_mean', float('nan')):.3f}", f"{r.get('oneway_pct_mean', float('nan')):.3f}",
            f"{r.get('oneway_pct_max', float('nan')):.3f}", str(r["new_folds"]), str(r["flips"]), str(r["flips_as_used"]),
            str(r["source_flips"]), f"{r['relief_survival_pct']:.1f}",
        ]))
    print("\nround trip Eq. (4.9) per thesis expression (%):")
    print("kind | " + " | ".join(THESIS7))
    for r in rows:
        print(r["kind"] + " | " + " | ".join(f"{r['rt_thesis7'][n]:.3f}" for n in THESIS7))
    print("\nworst shapes, motion recovered on the target surface (%, Procrustes on all / on the measured vertices):")
    for r in rows:
        worst = sorted(r["rt_on_target_per_shape"].items(), key=lambda kv: kv[1][0])[:5]
        print(r["kind"] + ": " + ", ".join(f"{n} {a:.1f}/{b:.1f}" for n, (a, b) in worst))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "n_shapes": len(tpl.names)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
