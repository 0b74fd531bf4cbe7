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
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from lifelike import __version__
from lifelike.errors import OutputError, UsageError
from lifelike.io.atomic import output_error
from lifelike.io.images import encode_png, save_png
from lifelike.io.obj import write_obj
from lifelike.io.units import export_transform
from lifelike.pictures import PICTURE_MAX_SIDE, fit_side, label, landmarks_picture, lighting_picture, to_uint8
from lifelike.types import PixelSurface

__all__ = ["prepare_output", "staged_output", "write_outputs", "write_json", "result_document", "RESULT_SCHEMA", "save_png",
           "MapWindow", "map_window", "MAP_MAX_SIDE"]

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


def result_document(character, files: dict[str, str], *, window: "MapWindow | None" = None) -> dict:
    """The ``result.json`` content for a character (JSON-ready, deterministic but for seconds).

    ``window`` (default: :func:`map_window` of the character) is where the maps sit in the photo.
    """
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


#: Longest side of the maps and textures (photo, albedo, normal, displacement, detail, wrinkles).
#: They cover the face's box only (:class:`MapWindow`); a box larger than this is downscaled, and
#: ``result.json``'s ``maps`` section records the box and the scale.
MAP_MAX_SIDE = 4096
#: Rows of the normal map computed at once (its float64 temporaries stay ~100 MB at any photo size).
_BAND_ROWS = 512
#: The contact sheet renders 320 px panels: more vertices than this add nothing but time.
_SHEET_VERTICES = 40_000


@dataclass(frozen=True)
class MapWindow:
    """The part of the photo the texture maps cover, and the size they are saved at.

    The grid mesh's UVs address the whole photo (``uv = (pixel + 0.5) / photo size``, v up); the
    exported meshes get :meth:`uv`, which addresses this box instead, so a 16 MP photo whose face
    fills a third of it gives maps of that third, at full resolution up to :data:`MAP_MAX_SIDE`.

    Attributes
    ----------
    box : (x0, y0, x1, y1) int
        Photo pixels covered (x1, y1 exclusive).
    photo_size : (w, h) int
    size : (w, h) int
        Pixels of the saved maps (the box's size, or less when it exceeds ``MAP_MAX_SIDE``).
    """

    box: tuple[int, int, int, int]
    photo_size: tuple[int, int]
    size: tuple[int, int]

    @classmethod
    def around(cls, mask: np.ndarray, pixels: np.ndarray, *, margin: int = 8,
               max_side: int = MAP_MAX_SIDE) -> "MapWindow":
        """The box of ``mask`` and the vertices' ``pixels`` (n, 2) ``(col, row)``, grown by ``margin``."""
        height, width = mask.shape
        xs = np.concatenate([np.flatnonzero(mask.any(axis=0)), pixels[:, 0]])
        ys = np.concatenate([np.flatnonzero(mask.any(axis=1)), pixels[:, 1]])
        if len(xs) == 0:
            box = (0, 0, width, height)
        else:
            box = (max(int(xs.min()) - margin, 0), max(int(ys.min()) - margin, 0),
                   min(int(xs.max()) + margin + 1, width), min(int(ys.max()) + margin + 1, height))
        w, h = box[2] - box[0], box[3] - box[1]
        factor = min(1.0, max_side / max(w, h))
        return cls(box=box, photo_size=(width, height), size=(max(1, round(w * factor)), max(1, round(h * factor))))

    @property
    def scale(self) -> float:
        """Map pixels per photo pixel (1 unless the box exceeded the cap)."""
        return self.size[0] / (self.box[2] - self.box[0])

    @property
    def slices(self) -> tuple[slice, slice]:
        return slice(self.box[1], self.box[3]), slice(self.box[0], self.box[2])

    def fit(self, image: np.ndarray) -> np.ndarray:
        """The box of a photo-sized ``image`` (a view), resized to :attr:`size` if needed."""
        crop = image[self.slices]
        if (crop.shape[1], crop.shape[0]) == self.size:
            return crop
        if crop.dtype == bool:
            crop = crop.astype(np.uint8) * 255
        return cv2.resize(crop, self.size, interpolation=cv2.INTER_AREA)

    def uv(self, uv: np.ndarray) -> np.ndarray:
        """Photo UVs (v up) -> UVs of the maps."""
        (x0, y0, x1, y1), (width, height) = self.box, self.photo_size
        u = (uv[:, 0] * width - x0) / (x1 - x0)
        v = 1.0 - ((1.0 - uv[:, 1]) * height - y0) / (y1 - y0)
        return np.column_stack([u, v])

    def document(self) -> dict:
        return {"uv_space": "the maps cover box_px of the photo (x0, y0, x1, y1; x1, y1 exclusive); "
                            "u = (col + 0.5 - x0) / (x1 - x0), v = 1 - (row + 0.5 - y0) / (y1 - y0)",
                "box_px": list(self.box), "size_px": list(self.size), "map_px_per_photo_px": round(self.scale, 6),
                "max_side_px": MAP_MAX_SIDE}


def map_window(character) -> MapWindow:
    """The :class:`MapWindow` of a character: its face mask and every vertex of its mesh."""
    return MapWindow.around(character.surface.mask, character.mesh.pixel if character.mesh.pixel is not None
                            else np.zeros((0, 2), np.int64))


def _write_files(character, folder: Path) -> tuple[dict[str, str], dict[str, np.ndarray], MapWindow]:
    """Each writer puts its file(s) in ``folder``.

    Returns ``{role: relative path}``, ``{relative path: reduced copy}`` of the pictures larger than
    the report embeds (so the report need not decode them again), and the maps' window.
    """
    from concurrent.futures import ThreadPoolExecutor

    from lifelike.face.coarse import grid_mesh
    from lifelike.io.gltf import GltfTexture, write_glb
    from lifelike.io.ply import write_ply
    from lifelike.io.usd import write_usd
    from lifelike.viewer.report import MAX_EMBED_SIDE

    (folder / "maps").mkdir()
    transform = export_transform(character.landmarks)
    window = map_window(character)
    files: dict[str, str] = {}
    reduced: dict[str, np.ndarray] = {}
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

        photo_u8, normal, displacement_scale = _write_images(character, window, save)
        for future in pending:  # the USD packs the maps; a full disk surfaces here
            future.result()
    normal_png = None if normal is None else normal.result()
    detail, hair = character.detail, character.hair

    rig = character.rig
    morph_targets = strand_targets = None
    if rig is not None:
        morph_targets = {name: rig.deltas[k] for k, name in enumerate(rig.names)}
        if character.strand_deltas is not None:
            strand_targets = {name: character.strand_deltas[k] for k, name in enumerate(rig.names)}

    from lifelike.head.template import smooth_boundaries

    # the grid's border is a staircase of cells: the exported face ends on smoothed loops instead
    # (the border vertices slide along it, their UVs stay on their pixels)
    mesh = replace(character.mesh, uv=window.uv(character.mesh.uv),
                   vertices=smooth_boundaries(character.mesh.vertices, character.mesh.triangles))
    strands = None if hair is None or hair.strands.n_strands == 0 else hair.strands
    extra_meshes = None
    if detail is not None:  # the viewer's coarse-vs-detailed toggle
        coarse = grid_mesh(character.coarse_surface, stride=character.stride)
        extra_meshes = {"coarse": replace(coarse, uv=window.uv(coarse.uv),
                                          vertices=smooth_boundaries(coarse.vertices, coarse.triangles))}
    hair_color = _hair_colour(character)
    sparse = not (character.options is not None and character.options.dense_morphs)
    # With the head, character.glb / .usdz are the whole head (standard topology) and the
    # pixel-aligned face is face.glb / .obj / .ply; without it (fast, --output-face-only) the face
    # is the character.
    stem = "character" if character.head is None else "face"
    write_glb(folder / f"{stem}.glb", mesh, transform=transform, hair_color=hair_color, sparse=sparse,
              # JPEG for the photo: 10x smaller and ~50x faster to encode than PNG; it was a JPEG anyway.
              base_color=GltfTexture(image=photo_u8, name="photo", mime_type="image/jpeg"),
              normal_map=None if normal_png is None else GltfTexture(image=normal_png, name="normal"),
              morph_targets=morph_targets, strands=strands, strand_morph_targets=strand_targets,
              extra_meshes=extra_meshes, extras={"lifelike": __version__})
    files["glb" if character.head is None else "face_glb"] = f"{stem}.glb"
    if character.head is None:
        # .usdz: the binary crate and its textures in one file; 5x faster to write than .usda text
        # and a quarter of its size (the USD tools and Blender open it directly). With the head,
        # character.usdz is the head and the face is not written again as USD (face.glb has it).
        write_usd(folder / "character.usdz", mesh, transform=transform, texture_path=folder / "maps/photo.png",
                  normal_map_path=None if normal_png is None else folder / "maps/normal.png",
                  displacement_map_path=None if detail is None else folder / "maps/displacement.png",
                  # UsdPreviewSurface reads a 16-bit texel as count / 65535 in [0, 1].
                  displacement_scale=65535 * _displacement_metres(displacement_scale, transform),
                  displacement_bias=-32768 * _displacement_metres(displacement_scale, transform),
                  blendshapes=morph_targets, strands=strands, strand_blendshapes=strand_targets, hair_color=hair_color,
                  sparse=sparse)
        files["usd"] = "character.usdz"
    write_obj(folder / f"{stem}.obj", mesh, texture_path=folder / "maps/photo.png", transform=transform)
    files["obj"] = f"{stem}.obj"
    attributes = {}
    if detail is not None and mesh.pixel is not None:
        attributes["displacement"] = detail.displacement[mesh.pixel[:, 1], mesh.pixel[:, 0]]
    write_ply(folder / f"{stem}.ply", mesh, transform=transform, vertex_attributes=attributes)
    files["ply"] = f"{stem}.ply"
    if character.head is not None:
        from lifelike.head.output import write_head

        files.update(write_head(character, folder, head=character.head, hair_color=hair_color))
    return files, reduced, window


def _write_images(character, window: MapWindow, save):
    """The maps (in the window) and the pictures, each through ``save(role, relative, image, bits)``.

    Returns the photo texture (uint8), the normal map's pending PNG bytes (or None) and the
    displacement map's scale (pixel units per count).
    """
    photo_u8 = to_uint8(window.fit(character.photo.pixels))
    save("texture", "maps/photo.png", photo_u8)
    save("albedo", "maps/albedo.png", to_uint8(window.fit(character.lighting.albedo)))
    save("landmarks_picture", "landmarks.png",
         landmarks_picture(character.photo.pixels, character.landmarks, character.coarse,
                           glasses=None if character.hair is None else character.hair.glasses))
    save("lighting_picture", "lighting.png",
         lighting_picture(character.photo.pixels, character.coarse_surface or character.surface, character.lighting))

    normal = None
    displacement_scale = 0.0
    detail = character.detail
    if detail is not None:
        from lifelike.detail.maps import displacement_map, side_by_side, wrinkle_picture

        detail_box, coarse_box = _crop_detail(detail, character.coarse_surface, window.slices)
        normal = save("normal_map", "maps/normal.png", _fit_to(window, _banded_normal_map(detail_box, coarse_box)))
        displacement, displacement_scale = displacement_map(detail_box, coarse_box)
        save("displacement_map", "maps/displacement.png", _fit_to(window, displacement), bits=16)
        detail_png = detail_box.detail_map.astype(np.float32)  # DT in [-1, 1] -> [0, 1] (encode_png clips)
        detail_png *= 0.5
        detail_png += 0.5
        save("detail_map", "maps/detail.png", _fit_to(window, detail_png))
        save("wrinkles_map", "maps/wrinkles.png", window.fit(detail.wrinkle_mask))
        save("wrinkles_picture", "wrinkles.png", fit_side(wrinkle_picture(character.photo.pixels, detail)))
        save("detail_picture", "detail.png",
             fit_side(side_by_side(*_shrunk(detail_box, coarse_box, panels=2), character.lighting.coefficients)))

    hair = character.hair
    if hair is not None:
        for name, image in _hair_pictures(character, window).items():
            save(f"hair_{name}", f"maps/hair_{name}.png", image)
    if character.rig is not None:
        save("expressions_picture", "expressions.png", _contact_sheet(character))
    return photo_u8, normal, displacement_scale


def _fit_to(window: MapWindow, image: np.ndarray) -> np.ndarray:
    """An image of the window's box (already cropped) at the window's saved size."""
    if (image.shape[1], image.shape[0]) == window.size:
        return image
    return cv2.resize(image, window.size, interpolation=cv2.INTER_AREA)


def _crop_detail(detail, surface, slices):
    """The detail result and the coarse surface restricted to ``slices`` (views, no copies)."""
    rows, cols = slices
    cropped = replace(detail, displacement=detail.displacement[rows, cols], depth=detail.depth[rows, cols],
                      normals=detail.normals[rows, cols], wrinkle_mask=detail.wrinkle_mask[rows, cols],
                      detail_map=detail.detail_map[rows, cols], albedo=detail.albedo[rows, cols])
    return cropped, PixelSurface(depth=surface.depth[rows, cols], normals=surface.normals[rows, cols],
                                 mask=surface.mask[rows, cols])


def _shrunk(detail, surface: PixelSurface, *, panels: int):
    """Normals and mask shrunk (area-averaged, renormalised) so ``panels`` pictures of them side by
    side fit :data:`~lifelike.pictures.PICTURE_MAX_SIDE`: shading 16 MP to show 2 MP is waste."""
    height, width = surface.mask.shape
    factor = PICTURE_MAX_SIDE / max(panels * width, height)
    if factor >= 1.0:
        return detail, surface
    size = (max(1, round(width * factor)), max(1, round(height * factor)))

    def normals(n):
        n = cv2.resize(np.ascontiguousarray(n), size, interpolation=cv2.INTER_AREA)
        return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)

    mask = cv2.resize(surface.mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    depth = cv2.resize(np.ascontiguousarray(surface.depth), size, interpolation=cv2.INTER_NEAREST)
    # Only the normals of the detail result are read by the pictures it goes to.
    return replace(detail, normals=normals(detail.normals)), PixelSurface(depth=depth, normals=normals(surface.normals), mask=mask)


def _banded_normal_map(detail, surface) -> np.ndarray:
    """:func:`lifelike.detail.maps.normal_map`, computed a band of rows at a time (it is per pixel)."""
    from lifelike.detail.maps import normal_map

    height = surface.mask.shape[0]
    out = np.empty(surface.mask.shape + (3,), np.uint8)
    for r0 in range(0, height, _BAND_ROWS):
        band = slice(r0, min(r0 + _BAND_ROWS, height))
        part, part_surface = _crop_detail(detail, surface, (band, slice(None)))
        out[band] = normal_map(part, part_surface)
    return out


def _hair_pictures(character, window: MapWindow) -> dict[str, np.ndarray]:
    """The hair stage's pictures (:mod:`lifelike.hair.pictures`); the two drawn over the photo are
    cropped to the face and the strands (they are pictures, not maps) and capped in size."""
    from lifelike.hair import pictures as hp

    hair, photo = character.hair, character.photo.pixels
    points = hair.strands.points[:, :2]
    traces = [t for t in hair.traces if len(t)]
    corners = np.concatenate([points, *traces, [window.box[:2], window.box[2:]]])
    pad = 0.03 * float(np.max(np.ptp(corners, axis=0)))
    x0, y0 = np.maximum(np.floor(corners.min(axis=0) - pad).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(corners.max(axis=0) + pad).astype(int) + 1, [photo.shape[1], photo.shape[0]])
    crop = (slice(y0, y1), slice(x0, x1))
    return {"M": hp.response_picture(hair), "O": hp.orientation_picture(hair), "H": hp.mask_picture(hair),
            "traces": fit_side(hp.traces_picture(hair, photo)[crop]),
            "strands": fit_side(hp.strands_picture(hair, photo)[crop]),
            "side": hp.side_picture(hair, character.surface.depth)}


def _contact_sheet(character, *, size: int = 320, columns: int = 8) -> np.ndarray:
    """The rest face and the sheet's expressions rendered side by side (Fig. 4.5), ``(h, w, 3)`` uint8.

    Renders with :func:`lifelike.rig.sheet.render_shapes` on a sparser grid of the same lattice
    (:func:`_sheet_mesh`) and tiles with OpenCV: matplotlib's import and layout cost 3 s per photo.
    """
    from lifelike.rig.sheet import render_shapes

    rig = character.rig
    shown = [k for k, name in enumerate(rig.names) if name in _SHEET_EXPRESSIONS] or list(range(min(8, len(rig.names))))
    keep, triangles = _sheet_mesh(character)
    rest = character.mesh.vertices[keep]
    images = render_shapes([rest] + [rest + rig.deltas[k][keep] for k in shown], triangles, size)
    names = ["neutral"] + [rig.names[k] for k in shown]
    tiles = [label(np.repeat(to_uint8(image)[:, :, None], 3, axis=2), name) for image, name in zip(images, names)]
    columns = min(columns, len(tiles))
    tiles += [np.full_like(tiles[0], 255)] * (-len(tiles) % columns)
    rows = [np.concatenate(tiles[r:r + columns], axis=1) for r in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


def _sheet_mesh(character) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (indices into the mesh) and triangles of a sparser grid for the contact sheet.

    The grid at a multiple of the mesh's stride has its vertices on the same pixel lattice (a
    block valid at the larger stride is valid at the smaller), so the rig's deltas apply to it.
    """
    mesh, stride = character.mesh, character.stride
    factor = int(np.ceil(np.sqrt(mesh.n_vertices / _SHEET_VERTICES)))
    if factor <= 1 or mesh.pixel is None:
        return np.arange(mesh.n_vertices), mesh.triangles
    from lifelike.face.coarse import grid_mesh

    sparse = grid_mesh(character.surface, stride=stride * factor)
    width = character.photo.width
    keys = mesh.pixel[:, 1] * width + mesh.pixel[:, 0]
    wanted = sparse.pixel[:, 1] * width + sparse.pixel[:, 0]
    order = np.argsort(keys)
    found = order[np.minimum(np.searchsorted(keys, wanted, sorter=order), len(keys) - 1)]
    if not np.array_equal(keys[found], wanted):  # not on the lattice (a user's stride?): all of it
        return np.arange(mesh.n_vertices), mesh.triangles
    return found, sparse.triangles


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
            "texels_measured": int(head.maps.seen.sum()), "mouth_pose": _jsonable(dict(head.wrap.pose or {})),
            "hair_follows": head.strands is not None, "texture": head.texture}


def _options_document(options) -> dict | None:
    """The options that shaped the character; the run's guards (time, memory) only decide whether it finishes."""
    if options is None:
        return None
    return {k: v for k, v in vars(options).items()
            if isinstance(v, (int, float, str, bool, type(None))) and k not in ("stage_timeout", "memory_limit_mb")}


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
