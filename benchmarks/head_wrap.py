"""Head wrap on random ICT faces (issue 10): how close the wrapped template head lands.

Each face: a random ICT-FaceKit identity (all 100 modes, N(0,1) clipped at 3 sigma) rendered from
the front (:mod:`lifelike.synthetic`), reconstructed by :func:`lifelike.pipeline.reconstruct`
(no hair, no rig), then wrapped (:func:`lifelike.head.wrap.wrap_head`). An orthographic photo
fixes no depth offset and the landmarks' depth scale is MediaPipe's, so, as in
:func:`lifelike.synthetic.depth_error_on_ict`, the reconstructed surface is similarity-aligned to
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

Usage: ``python benchmarks/head_wrap.py [--faces N] [--size PX] [--json PATH]``.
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

from lifelike.face.landmarks import IBUG68  # noqa: E402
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
    from lifelike.synthetic import render_face, sample_identity, skin_albedo, to_image_space
    from lifelike.types import Mesh

    vertices, _ = to_image_space(sample_identity(model, rng), size, size, reference=np.arange(model.face_vertices))
    render = render_face(Mesh(vertices, model.triangles), size, size,
                         directional_light(rng.normal([0, 0, -1], 0.3), ambient=0.35), skin_albedo(size, size, rng))
    t0 = time.perf_counter()
    character = reconstruct(photo_from_array(render.image), ReconstructOptions(hair=False, expressions=None))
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
    skin = template.skin_triangles
    surface_d = distance_to_mesh(face_v[seen], wrapped, skin)
    recon_d = np.linalg.norm(s * ours @ rot.T + t - truth, axis=1)
    fitted = s * result.landmarks @ rot.T + t
    lm_err = np.linalg.norm(fitted[:, :2] - vertices[model.landmarks68][:, :2], axis=1)
    stretch = wrap_stretch(result.aligned, result.mesh.vertices, skin)
    # the face: skin triangles the camera sees inside the reconstructed face
    frags = rasterize(result.mesh.vertices, skin, size, size, cull_backfaces=True)
    seen_tris = np.unique(frags.triangle[surface.mask & (frags.triangle >= 0)])
    on_face = np.zeros(len(skin), bool)
    on_face[seen_tris] = True
    detected = character.landmarks.points[IBUG68]
    lm_fit = np.linalg.norm(result.landmarks[:, :2] - detected[:, :2], axis=1)[list(WrapOptions().landmarks)]
    return {
        "surface %": 100 * float(surface_d.mean()) / face_size,
        "surface p95 %": 100 * float(np.percentile(surface_d, 95)) / face_size,
        "recon %": 100 * float(recon_d.mean()) / face_size,
        "landmarks %": 100 * float(lm_err.mean()) / face_size,
        "fit lm %": 100 * float(lm_fit.mean()) / face_size,
        "flips": triangle_flips(result.aligned, result.mesh.vertices, template.mesh.triangles),
        "stretch": float(stretch[on_face].max()),
        "stretch all": float(stretch.max()),
        "seconds": result.seconds,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=3, help="random ICT faces (default 3)")
    parser.add_argument("--size", type=int, default=512, help="render size in pixels (default 512)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    if not ICT_NPZ.is_file():
        print(f"ICT-FaceKit model not found at {ICT_NPZ}; see ../shared/data/SOURCES.md", file=sys.stderr)
        return 1
    from lifelike.synthetic import load_ict

    model = load_ict(ICT_NPZ)
    template = head_template()
    rng = np.random.default_rng(args.seed)
    rows = [one_face(model, rng, args.size, WrapOptions(), template) for _ in range(args.faces)]
    columns = list(rows[0])
    print_table(f"Head wrap on {args.faces} random ICT faces ({args.size} px)", ["face"] + columns,
                [[i] + [r[c] for c in columns] for i, r in enumerate(rows)])
    summary = {c: median([r[c] for r in rows]) for c in columns}
    summary["flips max"] = max(r["flips"] for r in rows)
    print_table("Medians", list(summary), [list(summary.values())])
    targets = {"surface % <= 2": summary["surface %"] <= 2, "0 flips": summary["flips max"] == 0,
               "stretch <= 2": max(r["stretch"] for r in rows) <= 2, "< 10 s": max(r["seconds"] for r in rows) < 10}
    print("\ntargets: " + ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in targets.items()))
    if args.json:
        args.json.write_text(json.dumps({"faces": rows, "median": summary, "targets": targets,
                                         "size": args.size, "seed": args.seed}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
