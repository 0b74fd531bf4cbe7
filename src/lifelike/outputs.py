"""Write a :class:`~lifelike.pipeline.Character` into an output folder, all or nothing.

Every file is first written into a hidden temporary folder beside OUTDIR; only when all of them
are complete is that folder renamed onto OUTDIR. A failure at any point (disk full, a bug, Ctrl-C)
leaves OUTDIR as it was: a complete result or nothing, never a partial one.

``result.json`` follows a versioned schema (:data:`RESULT_SCHEMA`); timing fields are the only
ones that change between runs on the same photo and seed.
"""

from __future__ import annotations

import contextlib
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
from lifelike.io.images import save_png
from lifelike.io.obj import write_obj
from lifelike.io.units import export_transform
from lifelike.pictures import landmarks_picture, lighting_picture, to_uint8

__all__ = ["prepare_output", "staged_output", "write_outputs", "write_json", "result_document", "RESULT_SCHEMA", "save_png"]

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
        "detail": None if character.detail is None else _jsonable(character.detail.summary()),
        "hair": None if character.hair is None else _jsonable(character.hair.summary()),
        "rig": None if character.rig is None else {
            "blendshapes": len(character.rig.names),
            "names": list(character.rig.names),
            "template": character.options.template or "anny default (MakeHuman + Face Units, CC0)",
            "hair_follows": character.strand_deltas is not None,
        },
        "options": _options_document(character.options),
        "files": files,
        "warnings": list(character.warnings),
        "seconds": dict(character.seconds),
    }


@contextlib.contextmanager
def staged_output(output: str | os.PathLike, *, force: bool = False):
    """Yield a hidden staging folder beside ``output``; on success it replaces ``output``.

    Any exception removes the staging folder and leaves ``output`` as it was; an ``OSError``
    becomes an :class:`~lifelike.errors.OutputError` naming the path and the fix.
    """
    output = prepare_output(output, force=force)
    parent = output.resolve().parent
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{output.name}.tmp-", dir=parent))
    except OSError as exc:
        raise output_error(parent, exc) from None
    try:
        yield staging
        _swap_into_place(staging, output)
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise output_error(output, exc) from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def write_outputs(character, output: str | os.PathLike, *, force: bool = False) -> dict:
    """Write every output of ``character`` into ``output`` atomically; return result.json's dict."""
    import time

    with staged_output(output, force=force) as staging:
        start = time.perf_counter()
        files = _write_files(character, staging)
        character.seconds["export"] = round(time.perf_counter() - start, 4)
        files["report"] = "report.html"
        result = result_document(character, files)
        write_json(staging / "result.json", result)
        _write_report(staging, result, files)
    return result


def write_json(path: Path, document: dict) -> None:
    """result.json style: indented, key order kept, a final newline."""
    path.write_text(json.dumps(document, indent=1, sort_keys=False) + "\n", encoding="utf-8")


def _write_files(character, folder: Path) -> dict[str, str]:
    """Each writer puts its file(s) in ``folder``; returns {role: relative path}."""
    from lifelike.face.coarse import grid_mesh
    from lifelike.io.gltf import GltfTexture, write_glb
    from lifelike.io.ply import write_ply
    from lifelike.io.usd import write_usd

    maps = folder / "maps"
    maps.mkdir()
    transform = export_transform(character.landmarks)
    photo_u8 = to_uint8(character.photo.pixels)
    files: dict[str, str] = {}

    def save(role: str, relative: str, image: np.ndarray, bits: int = 8) -> None:
        save_png(folder / relative, image, bits=bits)
        files[role] = relative

    save("texture", "maps/photo.png", photo_u8)
    save("albedo", "maps/albedo.png", to_uint8(character.lighting.albedo))
    save("landmarks_picture", "landmarks.png",
         landmarks_picture(character.photo.pixels, character.landmarks, character.coarse))
    save("lighting_picture", "lighting.png",
         lighting_picture(character.photo.pixels, character.coarse_surface or character.surface, character.lighting))

    normal_map = displacement = None
    displacement_scale = 0.0
    detail = character.detail
    if detail is not None:
        from lifelike.detail.maps import displacement_map, normal_map as detail_normal_map, side_by_side, wrinkle_picture

        coarse_surface = character.coarse_surface
        normal_map = detail_normal_map(detail, coarse_surface)
        displacement, displacement_scale = displacement_map(detail, coarse_surface)
        save("normal_map", "maps/normal.png", normal_map)
        save("displacement_map", "maps/displacement.png", displacement, bits=16)
        save("detail_map", "maps/detail.png", np.clip(detail.detail_map * 0.5 + 0.5, 0, 1))
        save("wrinkles_map", "maps/wrinkles.png", detail.wrinkle_mask.astype(np.float32))
        save("wrinkles_picture", "wrinkles.png", wrinkle_picture(character.photo.pixels, detail))
        save("detail_picture", "detail.png",
             side_by_side(detail, coarse_surface, character.lighting.coefficients))

    hair = character.hair
    if hair is not None:
        from lifelike.hair.pictures import save_pictures

        written = save_pictures(hair, character.photo.pixels, maps, surface_depth=character.surface.depth)
        for name, path in written.items():
            files[f"hair_{name}"] = str(Path(path).relative_to(folder))

    rig = character.rig
    morph_targets = strand_targets = None
    if rig is not None:
        morph_targets = {name: rig.deltas[k] for k, name in enumerate(rig.names)}
        if character.strand_deltas is not None:
            strand_targets = {name: character.strand_deltas[k] for k, name in enumerate(rig.names)}
        from lifelike.rig.sheet import contact_sheet

        shown = [k for k, name in enumerate(rig.names) if name in _SHEET_EXPRESSIONS] or list(range(min(8, len(rig.names))))
        contact_sheet(character.mesh.vertices, character.mesh.triangles, rig.deltas[shown],
                      [rig.names[k] for k in shown], folder / "expressions.png", columns=8)
        files["expressions_picture"] = "expressions.png"

    mesh = character.mesh
    strands = None if hair is None or hair.strands.n_strands == 0 else hair.strands
    extra_meshes = None
    if detail is not None:  # the viewer's coarse-vs-detailed toggle
        extra_meshes = {"coarse": grid_mesh(character.coarse_surface, stride=character.stride)}
    hair_color = _hair_colour(character)
    write_glb(folder / "character.glb", mesh, transform=transform, hair_color=hair_color,
              # JPEG for the photo: 10x smaller and ~50x faster to encode than PNG; it was a JPEG anyway.
              base_color=GltfTexture(image=photo_u8, name="photo", mime_type="image/jpeg"),
              normal_map=None if normal_map is None else GltfTexture(image=normal_map, name="normal"),
              morph_targets=morph_targets, strands=strands, strand_morph_targets=strand_targets,
              extra_meshes=extra_meshes, extras={"lifelike": __version__})
    files["glb"] = "character.glb"
    # .usdz: the binary crate and its textures in one file; 5x faster to write than .usda text
    # and a quarter of its size (the USD tools and Blender open it directly).
    write_usd(folder / "character.usdz", mesh, transform=transform, texture_path=folder / "maps/photo.png",
              normal_map_path=None if normal_map is None else folder / "maps/normal.png",
              displacement_map_path=None if displacement is None else folder / "maps/displacement.png",
              # UsdPreviewSurface reads a 16-bit texel as count / 65535 in [0, 1].
              displacement_scale=65535 * _displacement_metres(displacement_scale, transform),
              displacement_bias=-32768 * _displacement_metres(displacement_scale, transform),
              blendshapes=morph_targets, strands=strands, strand_blendshapes=strand_targets, hair_color=hair_color)
    files["usd"] = "character.usdz"
    write_obj(folder / "character.obj", mesh, texture_path=folder / "maps/photo.png", transform=transform)
    files["obj"] = "character.obj"
    attributes = {}
    if detail is not None and mesh.pixel is not None:
        attributes["displacement"] = detail.displacement[mesh.pixel[:, 1], mesh.pixel[:, 0]]
    write_ply(folder / "character.ply", mesh, transform=transform, vertex_attributes=attributes)
    files["ply"] = "character.ply"
    if character.head is not None:
        from lifelike.head.output import write_head

        files.update(write_head(character, folder, head=character.head))
    return files


#: The expressions the contact sheet shows (the thesis's Fig. 4.5 set, when the rig has them).
_SHEET_EXPRESSIONS = ("surprise", "kiss", "pain", "angry", "sing", "smile", "sad",
                      "jawOpen", "mouthSmileLeft", "browInnerUp", "eyeBlinkLeft")


def _hair_colour(character) -> tuple[float, float, float]:
    """The median photo colour under the hair map H (a black beard renders black, a grey one grey)."""
    default = (0.08, 0.06, 0.05)
    if character.hair is None:
        return default
    mask = character.hair.hair_mask((character.photo.height, character.photo.width))
    if mask.sum() < 20:
        return default
    return tuple(float(c) for c in np.median(character.photo.pixels[mask], axis=0))


def _displacement_metres(scale_px_per_count: float, transform) -> float:
    """Metres per 16-bit count of the displacement map (UsdPreviewSurface's scale)."""
    return float(scale_px_per_count * transform.scale)


def _write_report(folder: Path, result: dict, files: dict[str, str]) -> None:
    from lifelike.viewer.report import write_report

    # The decoded photo, not the input file: the report must not depend on the input's format.
    pictures = {"input": folder / files["texture"]}
    pictures.update({caption: folder / files[role] for role, caption in _CAPTIONS.items() if role in files})
    write_report(folder, result, pictures)


#: Report captions of the pictures, in the order the report shows them.
_CAPTIONS = {
    "landmarks_picture": "landmarks and coarse mesh",
    "lighting_picture": "lighting fit (Eq. 2.1)",
    "wrinkles_picture": "detected wrinkles (Fig. 2.2)",
    "detail_picture": "coarse vs detailed, same light",
    "hair_M": "hair: Gabor response M",
    "hair_O": "hair: orientation O",
    "hair_H": "hair: mask H",
    "hair_traces": "hair: traces by group",
    "hair_strands": "hair: strands over the photo",
    "hair_side": "hair: strands from the side",
    "head_png": "the whole head on the standard topology",
    "expressions_picture": "expressions",
}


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


def _options_document(options) -> dict | None:
    if options is None:
        return None
    return {k: v for k, v in vars(options).items() if isinstance(v, (int, float, str, bool, type(None)))}


def _jsonable(value):
    """Round floats and turn numpy values into JSON types (NaN becomes None)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return None if not np.isfinite(value) else round(float(value), 6)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    return value


def _round(array, decimals: int = 4):
    return np.round(np.asarray(array, dtype=np.float64), decimals).tolist()
