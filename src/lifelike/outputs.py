"""Write a :class:`~lifelike.pipeline.Character` into an output folder, all or nothing.

Every file is first written into a hidden temporary folder beside OUTDIR; only when all of them
are complete is that folder renamed onto OUTDIR. A failure at any point (disk full, a bug, Ctrl-C)
leaves OUTDIR as it was: a complete result or nothing, never a partial one.

``result.json`` follows a versioned schema (:data:`RESULT_SCHEMA`); timing fields are the only
ones that change between runs on the same photo and seed.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from lifelike import __version__
from lifelike.errors import OutputError, UsageError
from lifelike.io.atomic import output_error
from lifelike.io.obj import write_obj
from lifelike.io.units import export_transform
from lifelike.pictures import landmarks_picture, lighting_picture, to_uint8

__all__ = ["prepare_output", "write_outputs", "result_document", "RESULT_SCHEMA", "save_png"]

logger = logging.getLogger(__name__)

RESULT_SCHEMA = "lifelike.result/1"


def prepare_output(output: str | os.PathLike, *, force: bool = False) -> Path:
    """Check OUTDIR before any work: refuse a non-empty one without ``force``, or a file."""
    output = Path(output)
    if output.exists() and not output.is_dir():
        raise UsageError(f"{output} exists and is not a folder; choose another -o/--output")
    if output.is_dir() and any(output.iterdir()) and not force:
        raise UsageError(f"{output} is not empty; use --force to replace its contents, or choose another folder")
    parent = output.resolve().parent
    if not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise output_error(parent, exc) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into {parent}: permission denied (choose a folder you can write to)")
    return output


def save_png(path: Path, image: np.ndarray, *, bits: int = 8) -> None:
    """Save an RGB (or grey) image as PNG, 8 or 16 bits, raising OutputError on failure."""
    array = np.asarray(image)
    if array.dtype != np.uint8 and array.dtype != np.uint16:
        array = to_uint8(array) if bits == 8 else np.clip(array * 65535.0 + 0.5, 0, 65535).astype(np.uint16)
    if array.ndim == 3:
        array = array[:, :, ::-1]  # OpenCV writes BGR
    ok = cv2.imwrite(str(path), array)
    if not ok:
        raise OutputError(f"cannot write {path} (check free disk space and permissions)")


def result_document(character, files: dict[str, str]) -> dict:
    """The ``result.json`` content for a character (JSON-ready, deterministic but for seconds)."""
    from lifelike.pipeline import euler_degrees

    photo, landmarks, lighting = character.photo, character.landmarks, character.lighting
    transform = export_transform(landmarks)
    return {
        "schema": RESULT_SCHEMA,
        "lifelike_version": __version__,
        "input": {
            "path": photo.path,
            "width": photo.width,
            "height": photo.height,
            "original_width": photo.original_size[0],
            "original_height": photo.original_size[1],
            "downscale": photo.scale,
        },
        "camera": {
            "model": "orthographic",
            "image_space": "x right, y down (pixels, pixel centres at integers), z away from the camera (pixels)",
            "export_space": "metres, Y up, right-handed, face toward +Z",
            "export_scale_m_per_px": transform.scale,
            "export_origin_px": _round(transform.origin),
        },
        "head_pose": {
            "rotation": _round(character.head_rotation),
            "degrees": euler_degrees(character.head_rotation),
        },
        "face": {
            "index": landmarks.face_index,
            "faces_found": landmarks.n_faces,
            "confidence": round(landmarks.confidence, 6),
            "box_px": _round(landmarks.box),
            "size_px": round(landmarks.face_size, 4),
        },
        "landmarks": {
            "count": int(len(landmarks.points)),
            "points_2d_px": _round(landmarks.points[:, :2]),
            "points_3d_px": _round(landmarks.points),
            "points_3d_m": _round(transform.apply(landmarks.points), 6),
        },
        "mesh": {
            "vertices": character.mesh.n_vertices,
            "triangles": character.mesh.n_triangles,
            "stride_px": character.stride,
            "coarse_vertices": character.coarse.n_vertices,
            "coarse_triangles": character.coarse.n_triangles,
            "face_pixels": int(character.surface.mask.sum()),
        },
        "lighting": {
            "sh_coefficients": _round(lighting.coefficients, 6),
            "skin_albedo": _round(lighting.skin_albedo, 6),
            "residual_rms": round(float(lighting.residual_rms), 6),
            "iterations": int(lighting.iterations),
        },
        "files": files,
        "warnings": list(character.warnings),
        "seconds": dict(character.seconds),
    }


def write_outputs(character, output: str | os.PathLike, *, force: bool = False) -> dict:
    """Write every output of ``character`` into ``output`` atomically; return result.json's dict."""
    import time

    output = prepare_output(output, force=force)
    parent = output.resolve().parent
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{output.name}.tmp-", dir=parent))
    except OSError as exc:
        raise output_error(parent, exc) from None
    try:
        start = time.perf_counter()
        files = _write_files(character, staging)
        character.seconds["export"] = round(time.perf_counter() - start, 4)
        result = result_document(character, files)
        text = json.dumps(result, indent=1, sort_keys=False) + "\n"
        (staging / "result.json").write_text(text, encoding="utf-8")
        _swap_into_place(staging, output)
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise output_error(output, exc) from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def _write_files(character, folder: Path) -> dict[str, str]:
    """Each writer puts its file(s) in ``folder``; returns {role: relative path}."""
    from lifelike.io.gltf import GltfTexture, write_glb

    (folder / "maps").mkdir()
    transform = export_transform(character.landmarks)
    photo_u8 = to_uint8(character.photo.pixels)
    albedo_u8 = to_uint8(character.lighting.albedo)
    files = {}
    save_png(folder / "maps" / "albedo.png", albedo_u8)
    files["albedo"] = "maps/albedo.png"
    write_obj(folder / "character.obj", character.mesh, texture_image=photo_u8, transform=transform)
    files["obj"] = "character.obj"
    write_glb(folder / "character.glb", character.mesh, transform=transform,
              base_color=GltfTexture(image=photo_u8, name="photo"))
    files["glb"] = "character.glb"
    save_png(folder / "landmarks.png", landmarks_picture(character.photo.pixels, character.landmarks, character.coarse))
    files["landmarks_picture"] = "landmarks.png"
    save_png(folder / "lighting.png", lighting_picture(character.photo.pixels, character.surface, character.lighting))
    files["lighting_picture"] = "lighting.png"
    return files


def _swap_into_place(staging: Path, output: Path) -> None:
    if output.exists():
        old = output.with_name(f".{output.name}.old-{os.getpid()}")
        os.replace(output, old)
        try:
            os.replace(staging, output)
        except OSError:
            os.replace(old, output)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, output)
    # mkdtemp makes the folder 0700; results are ordinary files the user shares.
    os.chmod(output, 0o755)


def _round(array, decimals: int = 4):
    return np.round(np.asarray(array, dtype=np.float64), decimals).tolist()
