"""The CLI's other jobs: refine anyone's mesh with a photo's detail, and transfer expressions.

* ``refine`` (thesis 1.2.4 and 2.3: "a refinement step for any coarse reconstruction method"):
  a mesh already aligned with the photo gains the photo's wrinkles on its own vertices.
* ``transfer`` (chapter 4): a template's blendshapes onto any mesh file.
* ``animate`` (section 4.7): a performer's video drives a rig, frame by frame.

Both write their folder all-or-nothing (:func:`lifelike.outputs.staged_output`).

Mesh alignment for ``refine`` — the *camera sidecar*: by default the mesh's vertices are in image
space (x, y in pixels of the photo, z in the same units, away from the camera). Otherwise a JSON
file (``--camera``, or ``MESH.camera.json`` beside the mesh) gives the mapping::

    {"matrix": [[...4 numbers...], x4]}            # homogeneous 4x4: mesh coords -> image space
    {"export_scale_m_per_px": s, "export_origin_px": [ox, oy, oz]}   # lifelike's own export space

The second form is what ``result.json``'s ``camera`` section holds, so a lifelike GLB/OBJ (metres,
Y up) can be refined with another photo of the same framing.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np

from lifelike.errors import MeshInputError, UsageError
from lifelike.types import Mesh

__all__ = ["refine_job", "transfer_job", "animate_job", "load_camera", "EXPORT_FLIP"]

logger = logging.getLogger(__name__)

#: Image space <-> a Y-up, +Z-facing file (a rotation by 180 degrees about X).
EXPORT_FLIP = np.array([1.0, -1.0, -1.0])


def load_camera(path: str | os.PathLike) -> np.ndarray:
    """The 4x4 matrix of a camera sidecar (see the module docstring)."""
    try:
        document = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}: cannot read the camera sidecar ({exc}); give a JSON file") from None
    if "matrix" in document:
        matrix = np.asarray(document["matrix"], dtype=np.float64)
        if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
            raise UsageError(f"{path}: 'matrix' must be a finite 4x4 array")
        return matrix
    camera = document.get("camera", document)
    if "export_scale_m_per_px" in camera:
        scale = float(camera["export_scale_m_per_px"])
        origin = np.asarray(camera["export_origin_px"], dtype=np.float64)
        matrix = np.diag(np.append(EXPORT_FLIP / scale, 1.0))
        matrix[:3, 3] = origin
        return matrix
    raise UsageError(f"{path}: a camera sidecar needs 'matrix' or 'export_scale_m_per_px' + 'export_origin_px'")


def refine_job(photo_path, mesh_path, output, *, camera=None, method: str = "residual", force: bool = False) -> dict:
    """Refine ``mesh_path`` with the wrinkles of ``photo_path``; write OUTPUT; return its summary."""
    from lifelike.detail.maps import displacement_map, normal_map, wrinkle_picture
    from lifelike.detail.refine import refine_mesh
    from lifelike.face.coarse import surface_from_mesh
    from lifelike.io.images import load_photo
    from lifelike.io.formats import read_mesh
    from lifelike.outputs import save_png, staged_output, write_json, prepare_output

    prepare_output(output, force=force)
    photo = load_photo(photo_path)
    mesh = read_mesh(mesh_path, drop_degenerate=True)
    sidecar = Path(camera) if camera else Path(str(mesh_path) + ".camera.json")
    matrix = load_camera(sidecar) if (camera or sidecar.is_file()) else np.eye(4)
    image_mesh = Mesh(_apply(matrix, mesh.vertices), mesh.triangles, uv=mesh.uv)
    _check_overlap(image_mesh, photo, mesh_path)
    masks, glasses = _face_masks_or_none(photo)
    refined, detail = refine_mesh(photo.pixels, image_mesh, masks=masks, method=method, glasses_mask=glasses)
    surface = surface_from_mesh(image_mesh, (photo.height, photo.width))
    back = Mesh(_apply(np.linalg.inv(matrix), refined.vertices), mesh.triangles, uv=mesh.uv)
    suffix = Path(mesh_path).suffix.lower()
    with staged_output(output, force=force) as folder:
        (folder / "maps").mkdir()
        name = "refined" + (suffix if suffix in (".obj", ".ply", ".glb") else ".obj")
        _write_mesh(folder / name, back)
        displacement, scale = displacement_map(detail, surface)
        save_png(folder / "maps" / "displacement.png", displacement, bits=16)
        save_png(folder / "maps" / "normal.png", normal_map(detail, surface))
        save_png(folder / "wrinkles.png", wrinkle_picture(photo.pixels, detail))
        moved = np.linalg.norm(refined.vertices - image_mesh.vertices, axis=1)  # pixels
        summary = {"schema": "lifelike.refine/1", "photo": str(photo_path), "mesh": str(mesh_path), "output": name,
                   "vertices": mesh.n_vertices, "vertices_moved": int((moved > 1e-3).sum()),
                   "max_displacement_px": float(moved.max(initial=0.0)), "displacement_px_per_count": scale,
                   "detail": detail.summary()}
        write_json(folder / "result.json", _plain(summary))
    return summary


def transfer_job(target_path, output, *, template=None, expressions: str = "all", force: bool = False,
                 dense_morphs: bool = False) -> dict:
    """The template's blendshapes on the mesh in ``target_path``; write OUTPUT; return its summary.

    ``dense_morphs`` writes every morph target densely (importers without sparse accessors).
    """
    from lifelike.io.formats import read_mesh
    from lifelike.io.gltf import write_glb
    from lifelike.io.scene import CharacterExport
    from lifelike.io.units import AXES_ONLY
    from lifelike.io.usd import write_usd
    from lifelike.outputs import prepare_output, staged_output, write_json
    from lifelike.rig.sheet import contact_sheet
    from lifelike.rig.templates import default_template, select_expressions, template_from_file
    from lifelike.rig.transfer import ExpressionTransfer, write_expression_objs

    prepare_output(output, force=force)
    target_file = read_mesh(target_path)  # Y-up, +Z-facing, like every exchange format
    if template is None:
        source = default_template(expressions)
    else:
        source = select_expressions(template_from_file(template), expressions)
    # The library's image space is y down, z away: flip the file's axes in and out.
    target = Mesh(target_file.vertices * EXPORT_FLIP, target_file.triangles, uv=target_file.uv)
    rig = ExpressionTransfer(source, target).rig()
    export = CharacterExport(target, transform=AXES_ONLY, rig=rig, sparse=not dense_morphs)
    with staged_output(output, force=force) as folder:
        write_glb(folder / "rig.glb", export)
        write_usd(folder / "rig.usda", export)
        write_expression_objs(rig, folder / "expressions", transform=AXES_ONLY)
        contact_sheet(target.vertices, target.triangles, rig.deltas, list(rig.names), folder / "expressions.png")
        summary = {"schema": "lifelike.transfer/1", "target": str(target_path), "template": str(template or "default"),
                   "vertices": target.n_vertices, "blendshapes": len(rig.names), "names": list(rig.names)}
        write_json(folder / "result.json", summary)
    return summary


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _check_overlap(mesh: Mesh, photo, path) -> None:
    inside = ((mesh.vertices[:, 0] >= -0.5) & (mesh.vertices[:, 0] <= photo.width - 0.5)
              & (mesh.vertices[:, 1] >= -0.5) & (mesh.vertices[:, 1] <= photo.height - 0.5))
    if inside.mean() < 0.5:
        raise MeshInputError(
            f"{path}: only {inside.mean():.0%} of the mesh falls inside the {photo.width}x{photo.height} photo; "
            "give vertices in the photo's pixels, or a sidecar file with the mesh-to-photo matrix as camera",
            parameters=("camera",),
        )


def _face_masks_or_none(photo):
    """Landmark masks and the glasses frames when the photo has a face (eyes, mouth, brows and
    frames stay out of the detail); (None, None) without one."""
    from lifelike.errors import NoFaceError
    from lifelike.face.glasses import detect_glasses
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks

    try:
        landmarks = detect_landmarks(photo)
    except NoFaceError:
        logger.warning("no face found in the photo: the detail is sought over the whole mesh")
        return None, None
    return face_masks(landmarks, (photo.height, photo.width)), detect_glasses(photo.pixels, landmarks).mask


def _write_mesh(path: Path, mesh: Mesh) -> None:
    from lifelike.io.gltf import write_glb
    from lifelike.io.obj import write_obj
    from lifelike.io.ply import write_ply
    from lifelike.io.scene import CharacterExport

    writer = {".obj": write_obj, ".ply": write_ply, ".glb": lambda p, m: write_glb(p, CharacterExport(m))}[path.suffix]
    writer(path, mesh)


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (np.floating, float)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def animate_job(video_path, rig_path, output, *, step: int = 1, start: float | None = None, end: float | None = None,
                credit: str | None = None, face: int = 0, smooth: bool = True, pose_step: float = 5.0,
                force: bool = False) -> dict:
    """A performer's video drives a rig (thesis 4.7): animation GLB and USD (weights and head
    motion), Live Link CSV, preview sheet; ``smooth=False`` keeps the per-frame solve's raw values.
    ``pose_step``: degrees between the rig's calibration poses (:func:`~lifelike.video.rig_landmarks`
    ``wide_step``); 15 measures the rig in a third to a quarter of the renderings, at the price of false
    weights under large head turns (docs/design/video.md, "Pose whitening")."""
    from lifelike.outputs import prepare_output, staged_output, write_json
    from lifelike.rig.templates import template_from_file
    from lifelike.video import (SHARED_CLIP_CREDIT, capture_performance, performance_sheet, read_video, rig_landmarks,
                                track_landmarks, write_animation_glb, write_animation_usd, write_live_link_csv)

    if not pose_step > 0:
        raise UsageError(f"pose_step must be a positive number of degrees, not {pose_step}", parameters=("pose_step",))
    prepare_output(output, force=force)
    frames = read_video(video_path, step=step, start=start, end=end)
    tracks = track_landmarks(frames, face=face)  # a video without a face fails here, before the rig is read
    rig = template_from_file(rig_path)
    performance = capture_performance(tracks, rig, rig_lm=rig_landmarks(rig, wide_step=pose_step), smooth=smooth)
    if credit is None and Path(video_path).name == "openmpf_new_face_video-90.mp4":
        credit = SHARED_CLIP_CREDIT  # CC BY 2.0: its author is credited wherever its frames are shown
    with staged_output(output, force=force) as folder:
        write_animation_glb(folder / "animation.glb", rig, performance)
        write_animation_usd(folder / "animation.usda", rig, performance)
        write_live_link_csv(folder / "animation.csv", performance)
        performance_sheet(folder / "preview.png", frames, performance, rig, credit=credit)
        summary = {"schema": "lifelike.animate/1", "video": str(video_path), "rig": str(rig_path),
                   "frames": int(len(performance.weights)), "lost_frames": [int(i) for i in performance.lost],
                   "face": int(face), "found_fraction": float(tracks.tracked.mean()), "smoothed": bool(smooth),
                   "pose_step": float(pose_step),
                   "neutral_frame": int(performance.neutral_index), "blendshapes": list(performance.names),
                   "credit": credit}
        write_json(folder / "result.json", summary)
    return summary
