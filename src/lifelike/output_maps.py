"""The maps and pictures of an output folder, and the part of the photo the maps cover.

:class:`MapWindow` is the maps' UV space (ARCHITECTURE.md, "UV space"): the face's box in the
photo, capped at :data:`MAP_MAX_SIDE`. :func:`write_images` draws every map and picture of
:func:`lifelike.outputs.write_outputs` and hands each to the caller's PNG writer.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from lifelike.pictures import PICTURE_MAX_SIDE, fit_side, label, landmarks_picture, lighting_picture, to_uint8
from lifelike.types import PixelSurface

__all__ = ["MapWindow", "map_window", "write_images", "MAP_MAX_SIDE"]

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


def write_images(character, window: MapWindow, save):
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
