"""Head wrap on random ICT faces: how close the wrapped template head lands.

Each face: a random ICT-FaceKit identity (all 100 modes, N(0,1) clipped at 3 sigma) rendered from
the front (:mod:`lifelike.testing.faces`), reconstructed by :func:`lifelike.pipeline.reconstruct`
(no hair, no rig), then wrapped (:func:`lifelike.head.wrap.wrap_head`). An orthographic photo
fixes no depth offset and the landmarks' depth scale is MediaPipe's, so, as in
:func:`lifelike.testing.faces.depth_error_on_ict`, the reconstructed surface is similarity-aligned to
the true one over the pixels both cover, and that same transform is applied to the wrapped head.

Reported per face (medians over the faces in the summary):

* ``surface %``: mean distance from the true face's visible vertices (inside the reconstructed
  face) to the wrapped skin, % of the face size (diagonal of the true 68 landmarks' box);
  ``recon %`` is the same for the reconstructed surface itself (the floor the wrap inherits);
* ``landmarks %``: mean 2D distance of the wrapped head's 68 landmarks to the true ones (ICT's
  own landmark vertices: the detector's and the template's conventions differ from them), and
  ``fit lm %`` to the detected landmarks that pull;
* ``flips``: skin triangles whose normal turns over against the similarity-aligned template;
* ``stretch``: worst singular-value ratio of the wrap on a face triangle (a skin triangle the
  camera sees inside the reconstructed face): how anisotropically the UV layout's texels are
  stretched (1 = unchanged, the target is within 2x); ``stretch all`` on the whole skin;
* ``seconds``: the wrap alone (``recon s``: the reconstruction before it).

A second table runs the whole head (:func:`lifelike.head.output.build_head`: wrap, texture
cleaning, bake, rig) on shared photos (../shared/data/photos; by default the labelled ones with
glasses, 028 and 071), which have no ground truth: landmark reprojection (% of the interocular
distance), flips, worst face stretch, the glasses and not-skin share around the eyes before and
after cleaning (:func:`one_photo`), the hair cap, the stages' seconds (wall, and the head's CPU
seconds), the texels the bake measured and the mouth pose fitted to an open mouth, and the glasses'
left-overs in the cleaned photo (:func:`texture_residuals`: dark and light pixels round the mask
against the skin's local lightness, in the zone and ``beside`` the filled mask, the fill's lightness
above and below the eyes), the share of the brows' mask filled (``brows filled %``: skin painted over
the brows), with their medians on odd and even photo numbers; and the fill against the truth
(:func:`_fill_truth.fill_truth`: every glasses photo's filled mask carried onto each photo of the
run without glasses, filled, and compared with the skin it hides); the reprojection also by pose label (``labels.jsonl``) and half.

A contact sheet (``--sheet``) shows every photo's head: photo | front | side | smile, textured.

Usage: ``python benchmarks/head_wrap.py [--faces N] [--size PX] [--map-size S] [--photos glasses 028 ...]
[--no-photos] [--sheet PNG] [--tile PX] [--json PATH]``; ``--photos glasses --tile 512`` writes the
glasses photos' heads large enough to judge the glasses' left-overs on; ``--photos frontal three-quarter``
runs every photo the labels give either pose.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ICT_NPZ, median, print_table  # noqa: E402
from _fill_truth import fill_truth  # noqa: E402

from lifelike.face.landmarks import IBUG68  # noqa: E402
from lifelike.head.contour import CONTOUR, contour_lines, contour_normals  # noqa: E402
from lifelike.head.template import head_template  # noqa: E402
from lifelike.render.raster import rasterize  # noqa: E402
from lifelike.head.wrap import WrapOptions, wrap_head  # noqa: E402
from lifelike.rig.geometry import closest_point_on_triangles, similarity_procrustes, triangle_flips  # noqa: E402


def distance_to_mesh(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray, k: int = 16) -> np.ndarray:
    """(p,) distance of each point to the nearest of ``k`` candidate triangles (by centroid)."""
    centroids = vertices[triangles].mean(axis=1)
    _, cand = cKDTree(centroids).query(points, k=k)
    best = np.full(len(points), np.inf)
    for column in cand.T:
        tri = vertices[triangles[column]]
        _, d2 = closest_point_on_triangles(points, tri[:, 0], tri[:, 1], tri[:, 2])
        best = np.minimum(best, d2)
    return np.sqrt(best)


def wrap_stretch(rest: np.ndarray, moved: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(m,) ratio of the larger to the smaller singular value of each triangle's in-plane map."""
    def frame(v):
        e1, e2 = v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]]
        u = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
        n = np.cross(e1, e2)
        w = np.cross(n / np.linalg.norm(n, axis=1, keepdims=True), u)
        return np.stack([np.einsum("ij,ij->i", e1, u), np.einsum("ij,ij->i", e2, u)], 1), \
            np.stack([np.zeros(len(u)), np.einsum("ij,ij->i", e2, w)], 1)
    a_u, a_w = frame(rest)
    b_u, b_w = frame(moved)
    src = np.stack([np.stack([a_u[:, 0], a_u[:, 1]], 1), np.stack([a_w[:, 0], a_w[:, 1]], 1)], 1)  # (m, 2, 2) rows u, w
    dst = np.stack([np.stack([b_u[:, 0], b_u[:, 1]], 1), np.stack([b_w[:, 0], b_w[:, 1]], 1)], 1)
    jac = dst @ np.linalg.inv(src)
    sv = np.linalg.svd(jac, compute_uv=False)
    return sv[:, 0] / np.maximum(sv[:, 1], 1e-12)


def one_face(model, rng, size: int, options: WrapOptions, template) -> dict:
    from lifelike.io.images import photo_from_array
    from lifelike.pipeline import ReconstructOptions, reconstruct
    from lifelike.render.sh import directional_light
    from lifelike.testing.faces import render_face, sample_identity, skin_albedo, to_image_space
    from lifelike.types import Mesh

    vertices, _ = to_image_space(sample_identity(model, rng), size, size, reference=np.arange(model.face_vertices))
    render = render_face(Mesh(vertices, model.triangles), size, size,
                         directional_light(rng.normal([0, 0, -1], 0.3), ambient=0.35), skin_albedo(size, size, rng))
    t0 = time.perf_counter()
    character = reconstruct(photo_from_array(render.image), ReconstructOptions(hair=False, expressions=None, head=False))
    recon_s = time.perf_counter() - t0
    result = wrap_head(template, character.surface, character.landmarks, options)
    return evaluate(character, render, vertices, model, template, result) | {"recon s": recon_s}


def evaluate(character, render, vertices, model, template, result) -> dict:
    """The figures of one wrapped face against its ICT truth (see the module docstring)."""
    size = render.depth.shape[1]
    surface = character.surface
    both = surface.mask & render.mask
    rows, cols = np.nonzero(both)
    ours = np.column_stack([cols, rows, surface.depth[both]])
    truth = np.column_stack([cols, rows, render.depth[both]])
    s, rot, t = similarity_procrustes(ours, truth)
    wrapped = s * result.mesh.vertices @ rot.T + t
    face_size = float(np.linalg.norm(np.ptp(vertices[model.landmarks68], axis=0)))
    # true face vertices the camera sees, inside the reconstructed face
    face_v = vertices[: model.face_vertices]
    xy = np.rint(face_v[:, :2]).astype(np.int64).clip(0, size - 1)
    seen = both[xy[:, 1], xy[:, 0]] & (np.abs(face_v[:, 2] - render.depth[xy[:, 1], xy[:, 0]]) < 0.01 * size)
    surface_d = distance_to_mesh(face_v[seen], wrapped, template.skin_triangles)
    recon_d = np.linalg.norm(s * ours @ rot.T + t - truth, axis=1)
    fitted = s * result.landmarks @ rot.T + t
    lm_err = np.linalg.norm(fitted[:, :2] - vertices[model.landmarks68][:, :2], axis=1)
    return {
        "surface %": 100 * float(surface_d.mean()) / face_size,
        "surface p95 %": 100 * float(np.percentile(surface_d, 95)) / face_size,
        "recon %": 100 * float(recon_d.mean()) / face_size,
        "landmarks %": 100 * float(lm_err.mean()) / face_size,
    } | wrap_quality(character, template, result)


def wrap_quality(character, template, result) -> dict:
    """The figures that need no ground truth: landmark fit, flips, worst face stretch, seconds."""
    surface = character.surface
    h, w = surface.shape
    skin = template.skin_triangles
    stretch = wrap_stretch(result.aligned, result.mesh.vertices, skin)
    # the face: skin triangles the camera sees (in the photo's pose) inside the reconstructed face
    seen_by = result.posed if result.posed is not None else result.mesh.vertices
    frags = rasterize(seen_by, skin, w, h, cull_backfaces=True)
    seen_tris = np.unique(frags.triangle[surface.mask & (frags.triangle >= 0)])
    on_face = np.zeros(len(skin), bool)
    on_face[seen_tris] = True
    detected = character.landmarks.points[IBUG68]
    lm_fit = np.linalg.norm(result.landmarks[:, :2] - detected[:, :2], axis=1)[list(WrapOptions().landmarks)]
    return {
        "fit lm %": 100 * float(lm_fit.mean()) / character.landmarks.face_size,
        "flips": triangle_flips(result.aligned, result.mesh.vertices, template.mesh.triangles),
        "stretch": float(stretch[on_face].max()),
        "stretch all": float(stretch.max()),
        "seconds": result.seconds,
    }


def one_photo(name: str, pixels: np.ndarray, template, map_size: int, glasses_label: str | None = None) -> dict:
    """A shared photo: reconstruct, build the whole head (wrap, bake, rig), time it and measure it.

    ``lm % IOD``: mean 2D distance of the head's 68 landmarks in the photo's pose to the detected
    ones, % of the interocular distance (iris centres). The head's landmarks for this are the
    rig's (:func:`lifelike.rig.landmarks.template_landmarks`, lifted with a rim reach) attached
    to the head's skin, with the lids and inner lips at the head's margin points
    (``HeadTemplate.margin_triangle``: on the lid margins and the lips, each inner-lip point on
    its own lip), and the jaw contour (0-16) at its silhouette point in the photo's view
    (:func:`reprojection`; ``lm fixed jaw % IOD``: the same with the jaw at the rig's fixed points,
    the metric before); not the wrap's own (whose lid points sit on the sockets' back wall, where the
    detector's first hit MakeHuman's head); ``fitted lm % IOD`` is the wrap's own
    over the 52 it pulls (jaw, brows, nose, eye corners, outer lips). ``lm % IOD 3D``: the same
    distances against the detector's 3D iris distance, which a turned head does not foreshorten
    (the image's is 0.41 of it on the near-profile 008). ``not skin %``: of the photo pixels the
    bake may read around the eyes (within an eye width of them, eyes, brows and lids excluded),
    the share whose colour is not the skin's (:class:`lifelike.head.texture.SkinModel`), in the
    raw photo and in what the bake reads after cleaning (inpainted, not-skin pixels left out).
    ``glasses dark %`` / ``light %`` / ``fill dL``: the glasses' left-overs (:func:`texture_residuals`).
    """
    from lifelike.face.regions import grow_mask as _within
    from lifelike.head.output import build_head
    from lifelike.head.texture import SkinModel, clean_texture
    from lifelike.io.images import photo_from_array
    from lifelike.pipeline import ReconstructOptions, reconstruct

    character = reconstruct(photo_from_array(pixels), ReconstructOptions(expressions=None, head=False))
    t0, c0 = time.perf_counter(), time.process_time()
    head = build_head(character, template=template, map_size=map_size)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    posed = ", ".join(f"{u} {w:.1f}" for u, w in head.wrap.pose.items() if w >= 0.1) or "-"
    points = character.landmarks.points
    iod = float(np.linalg.norm(points[468, :2] - points[473, :2]))
    posed_head = head.wrap.posed if head.wrap.posed is not None else head.wrap.mesh.vertices
    # the refined head's first vertices are the template's own (head.subdivide keeps them first):
    # the rig's landmarks and the contour lines are found on those
    posed_head = posed_head[: len(template.mesh.vertices)]
    fixed, marched = reprojection(template, posed_head, points[IBUG68])
    lm_iod, lm_fixed = 100 * marched / iod, 100 * fixed / iod
    # a turned head foreshortens the eyes' distance in the image (008: to 0.41 of it): the same error
    # against the detector's 3D iris distance
    lm_iod3 = lm_iod * iod / float(np.linalg.norm(points[468] - points[473]))
    fitted = np.linalg.norm(head.wrap.landmarks[:, :2] - points[IBUG68][:, :2], axis=1)[list(WrapOptions().landmarks)]
    lm_fitted = 100 * float(fitted.mean()) / iod
    # the texture around the eyes: raw photo against what the bake reads
    masks, face = character.masks, character.landmarks.face_size
    eye_width = 0.5 * (np.linalg.norm(points[33, :2] - points[133, :2]) + np.linalg.norm(points[263, :2] - points[362, :2]))
    around = _within(masks.eyes, int(round(eye_width))) & ~_within(masks.eyes | masks.brows, int(round(0.02 * face)))
    clean = clean_texture(character)
    model = SkinModel.fit(character.photo.pixels, masks.face & ~around & ~_within(masks.eyes | masks.brows | masks.lips
                                                                                  | masks.mouth, int(round(0.03 * face))))
    raw = model.distance(character.photo.pixels[around]) > 4
    read = around & ~clean.exclude
    after = model.distance(clean.photo[read]) > 4
    return {"photo": name, "glasses": glasses_label or "-", "found": clean.glasses is not None,
            "lm % IOD": lm_iod, "lm % IOD 3D": lm_iod3, "lm fixed jaw % IOD": lm_fixed,
            "fitted lm % IOD": lm_fitted} | wrap_quality(character, template, head.wrap) | {
        "not skin % raw": 100 * float(raw.mean()), "not skin % read": 100 * float(after.sum()) / max(around.sum(), 1),
        "cap": "bald" if clean.hair is None else "hair"} | {
        f"glasses {k}": v for k, v in texture_residuals(character, clean).items()} | {
        "texture s": head.seconds["texture"], "bake s": head.seconds["bake"], "head s": total, "head cpu s": cpu,
        f"seen texels {map_size}": int(head.maps.seen.sum()), "mouth pose": posed,
        "brows filled %": 0.0 if clean.glasses is None else 100 * float(clean.glasses[masks.brows].mean())}, (character, head, clean)


def texture_residuals(character, clean, zone_reach: float = 0.02, ring: tuple = (0.03, 0.06), k: float = 3.0,
                      maps: bool = False):
    """Glasses left-overs in the cleaned photo: pixels in the frame zone (the glasses' mask grown
    by ``zone_reach`` of the face size, inside the face oval and above the nose tip; the eyes and their lashes
    (:func:`lifelike.head.leftovers.eye_guard`) where not filled, brows, lips and the hair stage's strands out) whose lightness departs from the skin's by more than ``k`` robust standard
    deviations (and at least 6 L) of the skin's local lightness, which follows the shading: the
    lightness of the skin ring ``ring`` (fractions of the face size) beyond the zone (skin by
    :class:`SkinModel`, distance <= 4, with the lightness weighted 0.35 and 1) averaged with Gaussian weights. ``dark
    %`` / ``light %``: share of the zone's pixels; ``fill dL above`` / ``below``: the median
    residual of the filled pixels above / below the eyes' line (0 = the skin's shading); ``beside``: the shares
    beyond the filled mask (the fill follows the shading, this reference does not: see fill_truth). ``maps``: also
    the (h, w) bool maps of the dark and the light pixels."""
    import cv2
    from scipy.ndimage import binary_fill_holes

    from lifelike.face.regions import grow_mask as _within
    from lifelike.head.texture import SkinModel

    if clean.glasses is None:
        none = dict.fromkeys(["dark %", "light %", "beside dark %", "beside light %", "fill dL above", "fill dL below",
                              "skin spread L"], 0.0)
        empty = np.zeros(clean.exclude.shape, bool)
        return (none, empty, empty) if maps else none
    masks, face, photo = character.masks, character.landmarks.face_size, character.photo.pixels
    hole = clean.glasses
    oval = binary_fill_holes(masks.face)
    # the eyes seen through clear lenses and their lashes are not judged (a dark lens's fill is)
    from lifelike.head.leftovers import eye_guard

    features = masks.brows | (eye_guard(masks, character.landmarks) & ~hole)
    hair = getattr(character, "hair", None)
    if hair is not None:
        features = features | hair.hair_mask(hole.shape)
    # the zone above the nose tip, lips out: nostrils and a moustache are not glasses
    from lifelike.head.texture import _below_nose

    judged = ~features & ~_below_nose(character.landmarks, hole.shape) & ~_within(masks.lips | masks.mouth, int(round(0.01 * face)))
    zone = _within(hole, int(round(zone_reach * face))) & oval & judged
    band = _within(hole, int(round(ring[1] * face))) & ~_within(hole, int(round(ring[0] * face))) & oval
    band &= ~_within(masks.eyes | masks.brows | masks.lips | masks.mouth, int(round(0.01 * face)))
    if hair is not None:
        band &= ~features
    fit_on = masks.face & ~_within(hole | masks.eyes | masks.brows | masks.lips, int(round(0.01 * face)))
    model, lit = SkinModel.fit(photo, fit_on), SkinModel.fit(photo, fit_on, lightness_weight=1.0)
    ys, xs = np.nonzero(band)
    # skin by the shading-tolerant test and by the one with the full lightness (a brown strand passes the first)
    keep = (model.distance(clean.photo[ys, xs]) <= 4) & (lit.distance(clean.photo[ys, xs]) <= 4)
    ys, xs = ys[keep], xs[keep]
    lightness = cv2.GaussianBlur(cv2.cvtColor(np.clip(clean.photo, 0, 1).astype(np.float32), cv2.COLOR_RGB2LAB)[..., 0],
                                 (0, 0), 1.0)
    # the skin's local lightness: the ring's, averaged with Gaussian weights (sigma ``ring[1]`` of the
    # face size) and normalised by the weights (a normalised convolution: it follows the shading
    # round the glasses, the lit forehead above and the cheeks below)
    sigma = ring[1] * face
    weight = np.zeros(hole.shape, np.float32)
    weight[ys, xs] = 1.0
    local = np.full(hole.shape, float(np.median(lightness[ys, xs])), np.float32)
    for scale in (4.0, 2.0, 1.0):  # where the ring is far (hair above the glasses), a wider average
        total = cv2.GaussianBlur(weight, (0, 0), scale * sigma)
        wide = cv2.GaussianBlur(lightness * weight, (0, 0), scale * sigma) / np.maximum(total, 1e-6)
        local = np.where(total > 0.02, wide, local)
    residual = lightness[ys, xs] - local[ys, xs]
    spread = 1.4826 * float(np.median(np.abs(residual - np.median(residual))))
    limit = max(k * spread, 6.0)
    zy, zx = np.nonzero(zone)
    r = lightness[zy, zx] - local[zy, zx]
    inside = hole[zy, zx]
    eye_line = float(character.landmarks.points[[33, 133, 263, 362], 1].mean())
    above, below = inside & (zy < eye_line), inside & (zy >= eye_line)
    share = lambda on: 100 * float(on.mean()) if on.size else 0.0  # noqa: E731
    figures = {"dark %": share(r < -limit), "light %": share(r > limit),
               "beside dark %": share(r[~inside] < -limit), "beside light %": share(r[~inside] > limit),
               "fill dL above": float(np.median(r[above])) if above.any() else 0.0,
               "fill dL below": float(np.median(r[below])) if below.any() else 0.0, "skin spread L": spread}
    if not maps:
        return figures
    dark, light = np.zeros(hole.shape, bool), np.zeros(hole.shape, bool)
    dark[zy[r < -limit], zx[r < -limit]] = True
    light[zy[r > limit], zx[r > limit]] = True
    return figures, dark, light


_RIM: dict = {}
_MARGIN_ROWS = [37, 38, 40, 41, 43, 44, 46, 47] + list(range(60, 68))


def _rim_landmarks(template) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (of ``template.mesh``) and barycentrics of the rig's 68 template landmarks on the
    head's skin (found once: it renders the template and runs the detector), the lids and inner
    lips replaced by the head's margin points. The rig's own put an upper-lid point (37) on the
    lower lid and every lower inner-lip point on the upper lip (its closed mouth: the nearest
    triangle), where the photo's open mouth then read as a 16 % error of a well-posed head."""
    if "value" not in _RIM:
        from lifelike.rig.hair import attach_roots
        from lifelike.rig.landmarks import template_landmarks
        from lifelike.rig.templates import default_template
        from lifelike.types import Mesh

        skin = np.flatnonzero(template.part[template.mesh.triangles[:, 0]] == 0)
        points = template_landmarks(default_template("arkit").rest)
        triangle, barycentric = attach_roots(Mesh(template.mesh.vertices, template.mesh.triangles[skin]), points)
        triangle = skin[triangle]
        triangle[_MARGIN_ROWS] = template.margin_triangle[_MARGIN_ROWS]
        barycentric[_MARGIN_ROWS] = template.margin_barycentric[_MARGIN_ROWS]
        _RIM["value"] = (triangle, barycentric)
    return _RIM["value"]


def reprojection(template, posed: np.ndarray, detected68: np.ndarray) -> tuple[float, float]:
    """Mean 2D distance (pixels) of the head's 68 landmarks to the detected ones, two ways: with
    every landmark at the rig's template point (:func:`_rim_landmarks`), and with the jaw contour
    (0-16) at its silhouette point instead (:mod:`lifelike.head.contour`: the point of its candidate
    line on the posed head's occluding contour in the photo's view). The detector's contour points
    are where the face's outline is, which slides over the skin as the head turns: a fixed vertex
    read 11 % IOD of jaw error on a three-quarter photo whose outline the head matched. Returns
    ``(fixed, marched)``; the marched one is the reported reprojection."""
    triangle, barycentric = _rim_landmarks(template)
    on_head = np.einsum("kj,kjd->kd", barycentric, posed[template.mesh.triangles[triangle]])[:, :2]
    if "lines" not in _RIM:
        _RIM["lines"] = contour_lines(template)
    marched = on_head.copy()
    marched[list(CONTOUR)] = _RIM["lines"].march(posed, contour_normals(detected68)) @ posed[:, :2]
    return (float(np.linalg.norm(on_head - detected68[:, :2], axis=1).mean()),
            float(np.linalg.norm(marched - detected68[:, :2], axis=1).mean()))


def _sheet_row(character, head, name: str, size: int = 256) -> np.ndarray:
    """One contact-sheet row: photo | head front | side | smile, the photo's name on it."""
    import tempfile

    import cv2

    from lifelike.head.output import _iris, _paint_helpers, head_picture

    colour, fraction = _iris(character, head)
    texture = _paint_helpers(head.maps.color, colour, fraction, head.template.patches)
    with tempfile.TemporaryDirectory() as folder:
        path = head_picture(character, head, Path(folder) / "row.png", size=size, texture=texture)
        row = cv2.imread(str(path))[:, :, ::-1].copy()
    cv2.putText(row, name, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
    return row


def _photo_set(choice: list[str]) -> dict:
    """The shared photos by name: ``name -> (pixels, glasses label, pose label)``; ``glasses``: the
    labelled photos with glasses; a pose label (``frontal``, ``three-quarter``, ...): the photos
    labelled so; ``all``: every one."""
    from _common import PHOTOS, shared_photos

    labels = {}
    labels_path = PHOTOS / "labels.jsonl"
    if labels_path.is_file():
        for line in labels_path.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                labels[Path(row["photo"]).stem] = row
    poses = {row.get("pose") for row in labels.values()}
    photos = shared_photos()
    wanted = set()
    for c in choice:
        if c == "all":
            wanted |= set(photos)
        elif c == "glasses":
            wanted |= {k for k, v in labels.items() if v.get("glasses", "none") != "none"}
        elif c in poses:
            wanted |= {k for k, v in labels.items() if v.get("pose") == c}
        else:
            wanted.add(c)
    return {k: (v, labels.get(k, {}).get("glasses"), labels.get(k, {}).get("pose")) for k, v in photos.items()
            if k in wanted}


def _print_reprojection(photos: list[dict]) -> None:
    """The landmark reprojection by pose label and by odd / even photo number: median, worst and
    how many photos are above the 1.5 % IOD target (the target reads per photo)."""
    rows = []
    for pose in sorted({r["pose"] for r in photos}) + ["all"]:
        for half, parity in (("odd", 1), ("even", 0), ("all", None)):
            chosen = [r for r in photos if (pose == "all" or r["pose"] == pose) and
                      (parity is None or (r["photo"].isdigit() and int(r["photo"]) % 2 == parity))]
            if chosen:
                lm, lm3 = [r["lm % IOD"] for r in chosen], [r["lm % IOD 3D"] for r in chosen]
                old = [r["lm fixed jaw % IOD"] for r in chosen]
                rows.append([pose, half, len(chosen), median(lm), max(lm), sum(v > 1.5 for v in lm), median(lm3),
                             max(lm3), median(old), max(old)])
    print_table("Landmark reprojection by pose and half (% IOD, jaw at its silhouette points; 3D: of the "
                "unforeshortened IOD; fixed: the jaw at the rig's fixed points)",
                ["pose", "half", "photos", "median", "max", "above 1.5", "3D median", "3D max", "fixed median",
                 "fixed max"], rows)


def _print_halves(photos: list[dict]) -> None:
    """The glasses' left-overs and the reprojection, medians over the photos found with glasses, on
    odd and even photo numbers (held-out halves: a rule fitted to one half must hold on the other)."""
    keys = ["glasses dark %", "glasses light %", "glasses beside dark %", "glasses beside light %", "glasses fill dL above",
            "glasses fill dL below", "brows filled %", "lm % IOD", "head cpu s"]
    rows = []
    for half, parity in (("odd", 1), ("even", 0), ("all", None)):
        chosen = [r for r in photos if r["found"] and r["photo"].isdigit() and (parity is None or int(r["photo"]) % 2 == parity)]
        if chosen:
            rows.append([half, len(chosen)] + [median([r[k] for r in chosen]) for k in keys])
    if rows:
        print_table("Photos with glasses found: medians by half", ["half", "photos"] + keys, rows)


def _print_truth(truth: list[dict]) -> list[dict]:
    """The fill-against-the-truth rows and their medians (:func:`_fill_truth.fill_truth`); ``truth`` back."""
    if truth:
        print_table("Glasses fill against the skin it replaces (faces without glasses, every glasses mask carried on)",
                    list(truth[0]), [list(r.values()) for r in truth])
        print_table("Fill against the truth: medians", ["mae", "above", "below", "|above|", "|below|"],
                    [[median([r[k] for r in truth]) for k in ("mae", "above", "below")]
                     + [median([abs(r[k]) for r in truth]) for k in ("above", "below")]])
    return truth


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=3, help="random ICT faces (default 3)")
    parser.add_argument("--size", type=int, default=512, help="render size in pixels (default 512)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--no-photos", action="store_true", help="skip the shared photos' table")
    parser.add_argument("--map-size", type=int, default=1024, help="texels per side of the photos' bake (default 1024)")
    parser.add_argument("--photos", nargs="+", default=["glasses", "028", "071"],
                        help="photo names, 'glasses' (the labelled ones with glasses), a pose label ('frontal', "
                             "'three-quarter', ...) or 'all' (default: glasses 028 071)")
    parser.add_argument("--tile", type=int, default=256, help="contact-sheet tile size in pixels (default 256)")
    parser.add_argument("--sheet", type=Path, default=Path("head_wrap_sheet.png"),
                        help="contact sheet of every head, front and side (default head_wrap_sheet.png)")
    args = parser.parse_args(argv)
    if not ICT_NPZ.is_file():
        print(f"ICT-FaceKit model not found at {ICT_NPZ}; see ../shared/data/SOURCES.md", file=sys.stderr)
        return 1
    from lifelike.testing.faces import load_ict

    model = load_ict(ICT_NPZ)
    template = head_template()
    rng = np.random.default_rng(args.seed)
    rows = [one_face(model, rng, args.size, WrapOptions(), template) for _ in range(args.faces)]
    summary = {}
    if rows:  # --faces 0: the photos only
        columns = list(rows[0])
        print_table(f"Head wrap on {args.faces} random ICT faces ({args.size} px)", ["face"] + columns,
                    [[i] + [r[c] for c in columns] for i, r in enumerate(rows)])
        summary = {c: median([r[c] for r in rows]) for c in columns}
        summary["flips max"] = max(r["flips"] for r in rows)
        print_table("Medians", list(summary), [list(summary.values())])
    photos, truth = [], []
    if not args.no_photos:
        import cv2

        sheet = []
        from lifelike.errors import LifelikeError

        skipped, carried, bare = [], {}, {}
        for name, (pixels, label, pose) in _photo_set(args.photos).items():
            try:
                row, (character, head, clean) = one_photo(name, pixels, template, args.map_size, label)
                row["pose"] = pose or "-"
            except LifelikeError as error:  # the detector finds no face on some of the labelled photos
                skipped.append(f"{name}: {error}")
                print(f"{name}: skipped ({error})", file=sys.stderr, flush=True)
                continue
            photos.append(row)
            if clean.glasses is not None:
                carried[name] = (clean.glasses, character.landmarks.points)
            else:
                bare[name] = character
            sheet.append(_sheet_row(character, head, f"{name} glasses: {label or '-'}", size=args.tile))
            print(f"{name}: lm {row['lm % IOD']:.2f} % IOD, head {row['head s']:.2f} s", file=sys.stderr, flush=True)
        columns_p = list(photos[0])
        print_table(f"Whole head on the shared photos (bake {args.map_size})", columns_p,
                    [[r[c] for c in columns_p] for r in photos])
        _print_halves(photos)
        _print_reprojection(photos)
        truth = _print_truth([{"photo": n} | r for n, c in bare.items() for r in fill_truth(c, carried)] if carried else [])
        args.sheet.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.sheet), np.concatenate(sheet, axis=0)[:, :, ::-1])
        print(f"contact sheet: {args.sheet}")
        if skipped:
            print("skipped: " + "; ".join(skipped))
    every = rows + photos
    targets = {"0 flips": max(r["flips"] for r in every) == 0, "stretch <= 2": max(r["stretch"] for r in every) <= 2,
               "head <= 4 CPU s": max([r["head cpu s"] for r in photos], default=0) <= 4}
    if summary:
        targets["surface % <= 1"] = summary["surface %"] <= 1
    if photos:
        targets["lm <= 1.5 % IOD"] = max(r["lm % IOD"] for r in photos) <= 1.5
    print("\ntargets (ICT faces and photos): " + ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in targets.items()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"faces": rows, "median": summary, "photos": photos, "fill truth": truth, "targets": targets,
                                         "size": args.size, "seed": args.seed, "map_size": args.map_size}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
