"""Write a :class:`~lifelike.pipeline.Character` into an output folder, all or nothing.

Every file is first written into a hidden temporary folder beside OUTDIR; only when all of them
are complete is that folder renamed onto OUTDIR. A failure at any point (disk full, a bug, Ctrl-C)
leaves OUTDIR as it was: a complete result or nothing, never a partial one.

``result.json`` follows a versioned schema (:data:`RESULT_SCHEMA`); timing fields are the only
ones that change between runs on the same photo and seed. The maps and pictures are drawn in
:mod:`lifelike.output_maps`; the meshes go through the writers of :mod:`lifelike.io` as one
:class:`~lifelike.io.scene.CharacterExport`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from lifelike import __version__
from lifelike.errors import OutputError, UsageError
from lifelike.io.atomic import output_error
from lifelike.io.images import encode_png, save_png
from lifelike.io.jsondata import jsonable
from lifelike.io.obj import write_obj
from lifelike.io.units import export_transform
from lifelike.output_maps import MAP_MAX_SIDE, MapWindow, map_window, write_images
from lifelike.pictures import fit_side
from lifelike.vectors import euler_degrees

__all__ = ["prepare_output", "staged_output", "write_outputs", "write_json", "result_document", "RESULT_SCHEMA", "save_png",
           "MapWindow", "map_window", "MAP_MAX_SIDE"]

logger = logging.getLogger(__name__)

RESULT_SCHEMA = "lifelike.result/1"


def prepare_output(output: str | os.PathLike, *, force: bool = False) -> Path:
    """Check OUTDIR before any work: refuse a non-empty one without ``force``, or a file."""
    output = Path(output)
    if output.exists() and not output.is_dir():
        raise UsageError(f"{output} exists and is not a folder; choose another output", parameters=("output",))
    if output.is_dir() and any(output.iterdir()) and not force:
        raise UsageError(f"{output} is not empty; use force to replace its contents, or choose another folder",
                         parameters=("force",))
    parent = output.resolve().parent
    if not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise output_error(parent, exc) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into {parent}: permission denied (choose a folder you can write to)")
    return output


def result_document(character, files: dict[str, str], *, window: "MapWindow | None" = None) -> dict:
    """The ``result.json`` content for a character (JSON-ready, deterministic but for seconds).

    ``window`` (default: :func:`map_window` of the character) is where the maps sit in the photo.
    """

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
        "glasses": (None if character.hair is None or character.hair.glasses is None
                    else character.hair.glasses.summary()),
        "rig": None if character.rig is None else {
            "blendshapes": len(character.rig.names),
            "names": list(character.rig.names),
            "template": character.options.template or "anny default (MakeHuman + Face Units, CC0)",
            "hair_follows": character.strand_deltas is not None,
        },
        "head": None if character.head is None else _head_document(character.head),
        "maps": (window or map_window(character)).document(),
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
        files, reduced, window = _write_files(character, staging)
        character.seconds["export"] = round(time.perf_counter() - start, 4)
        files["report"] = "report.html"
        result = result_document(character, files, window=window)
        write_json(staging / "result.json", result)
        _write_report(staging, result, files, reduced)
    return result


def write_json(path: Path, document: dict) -> None:
    """result.json style: indented, key order kept, a final newline."""
    path.write_text(json.dumps(document, indent=1, sort_keys=False) + "\n", encoding="utf-8")


def _write_files(character, folder: Path) -> tuple[dict[str, str], dict[str, np.ndarray], MapWindow]:
    """Each writer puts its file(s) in ``folder``.

    Returns ``{role: relative path}``, ``{relative path: reduced copy}`` of the pictures larger than
    the report embeds (so the report need not decode them again), and the maps' window.
    """
    (folder / "maps").mkdir()
    transform = export_transform(character.landmarks)
    window = map_window(character)
    files: dict[str, str] = {}
    reduced: dict[str, np.ndarray] = {}
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="lifelike-head-files") as pool:
        # the head's files (its own maps and meshes) are written beside the face's
        head_files = None
        if character.head is not None:
            from lifelike.head.output import write_head

            head_files = pool.submit(write_head, character, folder, head=character.head,
                                     hair_color=_hair_colour(character))
        _write_face_files(character, folder, window, transform, files, reduced)
        if head_files is not None:
            files.update(head_files.result())
    return files, reduced, window


def _write_face_files(character, folder: Path, window: MapWindow, transform, files: dict, reduced: dict) -> None:
    """The maps, pictures and the pixel-aligned face's meshes (the character's without the head)."""
    from lifelike.io.gltf import write_glb
    from lifelike.io.ply import write_ply
    from lifelike.io.usd import write_usd

    photo_u8, normal_png, displacement_scale = _save_images(character, folder, window, files, reduced)
    export = _face_export(character, window, transform, photo_u8, normal_png)
    mesh, detail = export.mesh, character.detail
    # With the head, character.glb / .usdz are the whole head (standard topology) and the
    # pixel-aligned face is face.glb / .obj / .ply; without it (fast, --output-face-only) the face
    # is the character.
    stem = "character" if character.head is None else "face"
    write_glb(folder / f"{stem}.glb", export)
    files["glb" if character.head is None else "face_glb"] = f"{stem}.glb"
    if character.head is None:
        # .usdz: the binary crate and its textures in one file; 5x faster to write than .usda text
        # and a quarter of its size (the USD tools and Blender open it directly). With the head,
        # character.usdz is the head and the face is not written again as USD (face.glb has it).
        metres = _displacement_metres(displacement_scale, transform)
        write_usd(folder / "character.usdz", replace(
            export, texture_file=folder / "maps/photo.png",
            normal_map_file=None if normal_png is None else folder / "maps/normal.png",
            displacement_file=None if detail is None else folder / "maps/displacement.png",
            # UsdPreviewSurface reads a 16-bit texel as count / 65535 in [0, 1].
            displacement_scale=65535 * metres, displacement_bias=-32768 * metres))
        files["usd"] = "character.usdz"
    write_obj(folder / f"{stem}.obj", mesh, texture_path=folder / "maps/photo.png", transform=transform)
    files["obj"] = f"{stem}.obj"
    attributes = {}
    if detail is not None and mesh.pixel is not None:
        attributes["displacement"] = detail.displacement[mesh.pixel[:, 1], mesh.pixel[:, 0]]
    write_ply(folder / f"{stem}.ply", mesh, transform=transform, vertex_attributes=attributes)
    files["ply"] = f"{stem}.ply"


def _save_images(character, folder: Path, window: MapWindow, files: dict, reduced: dict):
    """The maps and pictures of :func:`lifelike.output_maps.write_images` as PNG files in
    ``folder`` (their roles into ``files``, reduced copies for the report into ``reduced``).

    Returns the photo texture (uint8), the normal map's PNG bytes (or None) and the displacement
    map's scale (pixel units per count).
    """
    from lifelike.viewer.report import MAX_EMBED_SIDE

    # PNG encoding (zlib, outside the GIL) runs on two threads while the pictures are drawn.
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="lifelike-png") as encoder:
        pending = []

        def save(role: str, relative: str, image: np.ndarray, bits: int = 8):
            def write() -> bytes:
                data = encode_png(image, bits=bits)
                (folder / relative).write_bytes(data)
                return data

            pending.append(encoder.submit(write))
            files[role] = relative
            if (role in _CAPTIONS or role == "texture") and max(image.shape[:2]) > MAX_EMBED_SIDE:
                reduced[relative] = fit_side(np.asarray(image), MAX_EMBED_SIDE)
            return pending[-1]

        photo_u8, normal, displacement_scale = write_images(character, window, save)
        for future in pending:  # the USD packs the maps; a full disk surfaces here
            future.result()
    return photo_u8, None if normal is None else normal.result(), displacement_scale


def _face_export(character, window: MapWindow, transform, photo_u8: np.ndarray, normal_png: bytes | None):
    """The pixel-aligned face as a :class:`~lifelike.io.scene.CharacterExport` (maps' UVs, the
    rig, the strands that follow it, the coarse face for the viewer's toggle, the textures)."""
    from lifelike.face.coarse import grid_mesh
    from lifelike.head.template import smooth_boundaries
    from lifelike.io.gltf import GltfTexture
    from lifelike.io.scene import CharacterExport, ExtraMesh

    # the grid's border is a staircase of cells: the exported face ends on smoothed loops instead
    # (the border vertices slide along it, their UVs stay on their pixels)
    mesh = replace(character.mesh, uv=window.uv(character.mesh.uv),
                   vertices=smooth_boundaries(character.mesh.vertices, character.mesh.triangles))
    hair, rig = character.hair, character.rig
    extra_meshes = ()
    if character.detail is not None:  # the viewer's coarse-vs-detailed toggle
        coarse = grid_mesh(character.coarse_surface, stride=character.stride)
        extra_meshes = (ExtraMesh("coarse", replace(coarse, uv=window.uv(coarse.uv),
                                                    vertices=smooth_boundaries(coarse.vertices, coarse.triangles))),)
    return CharacterExport(
        mesh, transform=transform, rig=rig, strands=None if hair is None or hair.strands.n_strands == 0 else hair.strands,
        strand_deltas=None if rig is None else character.strand_deltas, hair_color=_hair_colour(character),
        extra_meshes=extra_meshes, extras={"lifelike": __version__},
        # JPEG for the photo: 10x smaller and ~50x faster to encode than PNG; it was a JPEG anyway.
        base_color=GltfTexture(image=photo_u8, name="photo", mime_type="image/jpeg"),
        normal_map=None if normal_png is None else GltfTexture(image=normal_png, name="normal"),
        sparse=not (character.options is not None and character.options.dense_morphs))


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


def _write_report(folder: Path, result: dict, files: dict[str, str], reduced: dict[str, np.ndarray]) -> None:
    from lifelike.viewer.report import write_report

    # The decoded photo (its face's box: the texture), not the input file: the report must not
    # depend on the input's format.
    pictures = {"input": folder / files["texture"]}
    pictures.update({caption: folder / files[role] for role, caption in _CAPTIONS.items() if role in files})
    write_report(folder, result, pictures, reduced={folder / path: image for path, image in reduced.items()})


#: Report captions of the pictures, in the order the report shows them.
_CAPTIONS = {
    "head_png": "the character (character.glb): photo | head front | side | smile",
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


def _head_document(head) -> dict:
    """result.json's ``head``: the standard-topology character (``character.glb`` / ``.usdz``)."""
    skin = head.parts["skin"]
    return {"template": "MakeHuman base mesh (CC0, anny)", "vertices": int(len(head.wrap.mesh.vertices)),
            "triangles": int(len(head.template.mesh.triangles)), "skin_vertices": skin.n_vertices,
            "parts": {name: mesh.n_vertices for name, mesh in head.parts.items()},
            "blendshapes": len(head.names), "map_px": int(head.maps.color.shape[0]),
            "texels_measured": int(head.maps.seen.sum()), "pose": _jsonable(dict(head.wrap.pose or {})),
            "hair_follows": head.strands is not None, "texture": head.texture}


def _options_document(options) -> dict | None:
    """The options that shaped the character; the run's guards (time, memory) only decide whether it finishes."""
    if options is None:
        return None
    return {k: v for k, v in vars(options).items()
            if isinstance(v, (int, float, str, bool, type(None))) and k not in ("stage_timeout", "memory_limit_mb")}


def _jsonable(value):
    """result.json's numbers: floats rounded to 6 decimals, numpy values as JSON types."""
    return jsonable(value, digits=6, strict=False)


def _round(array, decimals: int = 4):
    return np.round(np.asarray(array, dtype=np.float64), decimals).tolist()
