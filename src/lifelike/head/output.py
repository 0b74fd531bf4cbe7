"""The whole head as the character's files: ``character.glb``, ``character.usdz``, its maps and
``head.png`` (thesis section 5.5: the pipeline's animation-ready character).

:func:`build_head` runs wrap, bake and rig on a reconstructed character (:func:`bake_head`, which
needs no rig, then :func:`finish_head`); :func:`write_head`
writes the result (the pixel-aligned face goes to ``face.glb`` beside it, :mod:`lifelike.outputs`).
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from PIL import Image

from lifelike.head.bake import HeadMaps, bake_maps, mirror_vertices
from lifelike.head.rig import head_deltas, reroot_strands
from lifelike.head.subdivide import rebased_normal_map, refine_wrap, refined_samples, refined_template, residual_map
from lifelike.head.texels import texel_samples
from lifelike.head.template import PARTS, HeadTemplate, head_template
from lifelike.head.texture import clean_texture, hair_cap_shading, scalp_weights
from lifelike.head.wrap import WrapOptions, WrapResult, wrap_head
from lifelike.io.images import encode_png
from lifelike.io.units import export_transform
from lifelike.types import Mesh, Strands

__all__ = ["Head", "BakedHead", "build_head", "bake_head", "finish_head", "write_head", "head_picture"]

logger = logging.getLogger(__name__)

#: Midpoint refinements of the face skin the head carries by default (:mod:`lifelike.head.subdivide`).
REFINE_LEVELS = 1


@dataclass(frozen=True)
class Head:
    """A wrapped, baked and rigged head (image space).

    Attributes
    ----------
    template : HeadTemplate
    wrap : WrapResult
    parts : dict of str -> Mesh
        The wrapped head split by :data:`lifelike.head.template.PARTS` (``skin`` has the UVs).
    part_index : dict of str -> (n_i,) int64
        Vertices of ``wrap.mesh`` each part keeps.
    deltas : (K, N, 3) float32
        Blendshapes of the whole wrapped head (:func:`lifelike.head.rig.head_deltas`), the
        template's shapes that the character's rig has (:func:`head_shape_indices`).
    maps : HeadMaps
    strands : Strands or None
        Hair rooted on the skin; ``strand_deltas (K, P, 3)`` follow the shapes (Eq. (5.1)).
    strand_deltas : (K, P, 3) float64 or None
    seconds : dict of str -> float
    texture : dict, optional
        What the texture cleaning did (:func:`lifelike.head.texture.clean_texture`): glasses
        pixels inpainted, pixels left out as not skin, the hair cap's colour (None: bald).
    names : tuple of str
        The ``K`` shapes' names.
    """

    template: HeadTemplate
    wrap: WrapResult
    parts: dict
    part_index: dict
    deltas: np.ndarray
    maps: HeadMaps
    strands: Strands | None
    strand_deltas: np.ndarray | None
    seconds: dict
    texture: dict | None = None
    names: tuple[str, ...] = ()

    @property
    def uv(self) -> np.ndarray:
        """(N, 2) texture coordinates of every vertex of ``wrap.mesh`` (helpers: their patches)."""
        uv = np.zeros((len(self.wrap.mesh.vertices), 2))
        for name, index in self.part_index.items():
            uv[index] = self.parts[name].uv
        return uv

    def whole_mesh(self) -> Mesh:
        """Skin, eyes, teeth and tongue as one mesh in the vertex order of ``wrap.mesh`` (one atlas)."""
        return Mesh(self.wrap.mesh.vertices, self.template.mesh.triangles, uv=self.uv)


def _split(template: HeadTemplate, vertices: np.ndarray) -> tuple[dict, dict]:
    parts, index = {}, {}
    part_of_tri = template.part[template.mesh.triangles[:, 0]]
    for label, name in enumerate(PARTS):
        keep = np.flatnonzero(template.part == label)
        remap = np.full(len(vertices), -1, np.int64)
        remap[keep] = np.arange(keep.size)
        tris = remap[template.mesh.triangles[part_of_tri == label]]
        uv = template.mesh.uv[keep] if label == 0 else _helper_uv(template.mesh.vertices[keep], name, template.patches)
        parts[name] = Mesh(vertices[keep], tris, uv=uv)  # helpers: their painted patch (write_head)
        index[name] = keep
    return parts, index


def _skin_triangles(template: HeadTemplate) -> np.ndarray:
    """(m_s,) the whole mesh's triangle of each skin triangle (the order :func:`_split` keeps)."""
    return np.flatnonzero(template.part[template.mesh.triangles[:, 0]] == 0)


_HELPER_COLOURS = {"sclera": (0.86, 0.84, 0.80), "pupil": (0.02, 0.02, 0.02), "teeth": (0.88, 0.85, 0.76),
                   "tongue": (0.66, 0.33, 0.33)}


def _helper_uv(vertices_yup: np.ndarray, name: str, patches: dict) -> np.ndarray:
    """UVs of a helper in its patch of the atlas (:attr:`HeadTemplate.patches`): eyes by their
    front view (the cornea at the patch centre)."""
    u0, u1, v0, v1 = patches["eye" if name.startswith("eye") else name.split("_")[0]]
    c = vertices_yup.mean(axis=0)
    r = np.abs(vertices_yup[:, :2] - c[:2]).max(axis=0)
    local = 0.5 + 0.5 * (vertices_yup[:, :2] - c[:2]) / np.maximum(r, 1e-12)
    return np.column_stack([u0 + local[:, 0] * (u1 - u0), v0 + local[:, 1] * (v1 - v0)])


def _paint_helpers(texture: np.ndarray, iris_colour: np.ndarray, iris_fraction: float, patches: dict) -> np.ndarray:
    """A copy of ``texture`` with the helpers' patches painted (sclera, iris, pupil, teeth, tongue)."""
    out = texture.copy()
    n = out.shape[0]
    for key, (u0, u1, v0, v1) in patches.items():
        r0, r1, c0, c1 = int((1 - v1) * n), int(np.ceil((1 - v0) * n)), int(u0 * n), int(np.ceil(u1 * n))
        if key == "eye":
            yy, xx = np.mgrid[r0:r1, c0:c1]
            d = np.hypot((xx + 0.5) / n - (u0 + u1) / 2, (yy + 0.5) / n - (1 - (v0 + v1) / 2)) / ((u1 - u0) / 2)
            patch = np.empty(d.shape + (3,), np.float32)
            patch[...] = _HELPER_COLOURS["sclera"]
            patch[d < iris_fraction] = iris_colour
            patch[d < 0.4 * iris_fraction] = _HELPER_COLOURS["pupil"]
            out[r0:r1, c0:c1] = patch
        else:
            out[r0:r1, c0:c1] = _HELPER_COLOURS[key]
    return out


def _iris(character, head: "Head") -> tuple[np.ndarray, float]:
    """Mean photo colour inside the irises and the iris radius as a fraction of the eyeball's."""
    pts = character.landmarks.points
    photo = character.photo.pixels
    colours, fractions = [], []
    for centre, ring in ((468, range(469, 473)), (473, range(474, 478))):
        radius = np.linalg.norm(pts[list(ring), :2] - pts[centre, :2], axis=1).mean()
        x0, y0 = (np.maximum(np.floor(pts[centre, :2] - radius), 0)).astype(int)
        x1, y1 = (np.ceil(pts[centre, :2] + radius) + 1).astype(int)
        yy, xx = np.mgrid[y0:min(y1, photo.shape[0]), x0:min(x1, photo.shape[1])]
        inside = np.hypot(xx - pts[centre, 0], yy - pts[centre, 1]) < 0.8 * radius
        if inside.any():
            colours.append(np.median(photo[yy[inside], xx[inside]], axis=0))
        eye = head.parts["eye_left"].vertices
        fractions.append(radius / max(0.5 * np.ptp(eye[:, 0]), 1e-9))
    colour = np.mean(colours, axis=0) if colours else np.array([0.3, 0.2, 0.1])
    return colour.astype(np.float32), float(np.clip(np.mean(fractions), 0.3, 0.8))


def head_shape_indices(template_names, rig) -> list[int]:
    """Which of the head template's shapes the head carries: those of the character's rig, in the
    rig's order (``--expressions thesis7`` gives a head with the 7 mixes, ``--no-expressions`` one
    with none); all of the template's when the rig is a user template that shares none of its
    names (the head cannot carry another template's shapes; face.glb has them)."""
    if rig is None:
        return []
    index = {n: k for k, n in enumerate(template_names)}
    keep = [index[n] for n in rig.names if n in index]
    if not keep:
        logger.warning("the head carries its own template's shapes: the rig's template shares none of their names")
        return list(range(len(template_names)))
    return keep


def build_head(character, *, template: HeadTemplate | None = None, options: WrapOptions = WrapOptions(),
               map_size: int = 1024, refine: int = REFINE_LEVELS) -> Head:
    """Wrap the template head onto ``character`` (a :class:`lifelike.pipeline.Character`), bake,
    refine the face (``refine`` levels, :func:`bake_head`), rig."""
    return finish_head(bake_head(character, template=template, options=options, map_size=map_size, refine=refine),
                       character)


@dataclass(frozen=True)
class BakedHead:
    """What :func:`bake_head` made without the rig: the wrap, the parts and the baked maps
    (:func:`finish_head` adds the shapes and the re-rooted strands)."""

    template: HeadTemplate
    wrap: WrapResult
    parts: dict
    part_index: dict
    seen_skin: Mesh
    maps: HeadMaps
    seconds: dict
    texture: dict
    deltas: np.ndarray | None = None


def bake_head(character, *, template: HeadTemplate | None = None, options: WrapOptions = WrapOptions(),
              map_size: int = 1024, wrap: WrapResult | None = None, refine: int = REFINE_LEVELS) -> BakedHead:
    """The wrap (Algorithm 3 and the non-rigid fit), the clean texture and the bake of ``character``.

    Reads the photo, landmarks, masks, detailed surface, lighting and hair of ``character``,
    never its rig: the pipeline runs it beside the rig stage. ``wrap``: the wrap of ``template``
    onto ``character.surface`` made before (the pipeline makes it beside the hair stage, which
    the wrap does not read); its seconds are then the caller's to add. ``refine``: midpoint
    refinements of the face skin, displaced by the baked map (0: the template's topology); the
    result's ``template`` and ``wrap`` are then the refined ones (the template's vertices first).
    """
    template = template or head_template()
    seconds = {}
    if wrap is None:
        t0 = time.perf_counter()
        wrap = wrap_head(template, character.surface, character.landmarks, options)
        seconds["wrap"] = time.perf_counter() - t0
    parts, index = _split(template, wrap.mesh.vertices)
    skin = parts["skin"]
    t0 = time.perf_counter()
    clean = clean_texture(character)
    skin_yup = template.mesh.vertices[index["skin"]]
    scalp = None
    if clean.hair is not None:
        def shading(samples):
            return hair_cap_shading(samples.interpolate(skin_yup), template)

        scalp = (scalp_weights(template, skin_yup), clean.hair, clean.hair_albedo, shading)
    seconds["texture"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    mirror = mirror_vertices(skin_yup)
    # baked in the photo's pose (an open mouth's lips where the photo has them), worn neutral
    seen_skin = Mesh(wrap.posed[index["skin"]], skin.triangles, uv=skin.uv) if wrap.posed is not None else skin
    maps = bake_maps(seen_skin, mirror, character.surface, clean.photo, clean.albedo,
                     export_transform(character.landmarks), skin_colour=character.lighting.skin_albedo, size=map_size,
                     exclude=clean.exclude, scalp=scalp)
    seconds["bake"] = time.perf_counter() - t0
    summary = {"glasses_px_inpainted": 0 if clean.glasses is None else int(clean.glasses.sum()),
               "not_skin_px_left_out": int(clean.exclude.sum()),
               "hair_cap": None if clean.hair is None else [round(float(c), 4) for c in clean.hair]}
    t0 = time.perf_counter()
    deltas = head_deltas(template, wrap)  # the template's shapes, before the refinement carries them
    if refine:
        coarse, (refined, refinement) = template, refined_template(template, refine)
        wrap, offsets = refine_wrap(template, wrap, refined, refinement, maps)
        deltas = refinement.interpolate(deltas, axis=1)
        template = refined
        parts, index = _split(template, wrap.mesh.vertices)
        skin = parts["skin"]
        coarse_seen = seen_skin
        seen_skin = Mesh(wrap.posed[index["skin"]], skin.triangles, uv=skin.uv) if wrap.posed is not None else skin
        texels = texel_samples(coarse_seen, map_size)
        fine_texels = refined_samples(texels, refinement, _skin_triangles(coarse), skin, _skin_triangles(template),
                                      where=maps.seen[texels.rows, texels.cols])
        maps = replace(maps, normal=rebased_normal_map(maps, coarse_seen, seen_skin, fine_texels,
                                                       character.surface.normals, export_transform(character.landmarks)),
                       displacement=residual_map(maps, fine_texels, offsets[index["skin"]]))
    seconds["refine"] = time.perf_counter() - t0
    return BakedHead(template, wrap, parts, index, seen_skin, maps, seconds, summary, deltas)


def finish_head(baked: BakedHead, character) -> Head:
    """The :class:`Head` of a :func:`bake_head` result: the shapes the character's rig has
    (Eq. (4.5) with an identity correspondence) and the strands re-rooted on the skin (Eq. (5.1))."""
    template, wrap, index = baked.template, baked.wrap, baked.part_index
    seconds = dict(baked.seconds)
    t0 = time.perf_counter()
    keep = head_shape_indices(template.names, getattr(character, "rig", None))
    deltas = (head_deltas(template, wrap) if baked.deltas is None else baked.deltas)[keep]
    strands = strand_deltas = None
    if character.strands is not None and character.strands.n_strands:
        strands, strand_deltas = reroot_strands(baked.parts["skin"], character.strands, deltas[:, index["skin"]],
                                                posed=None if not wrap.pose else baked.seen_skin.vertices)
    seconds["rig"] = time.perf_counter() - t0
    logger.info("head: wrap %.2f s, texture %.2f s, bake %.2f s, rig %.2f s", seconds["wrap"], seconds["texture"],
                seconds["bake"], seconds["rig"])
    return Head(template, wrap, baked.parts, index, deltas, baked.maps, strands, strand_deltas, seconds,
                baked.texture, tuple(template.names[k] for k in keep))


def write_head(character, outdir: str | os.PathLike, *, head: Head | None = None, map_size: int = 1024,
               hair_color: tuple[float, float, float] = (0.08, 0.06, 0.05)) -> dict[str, str]:
    """Write the head as the character: ``character.glb``, ``character.usdz``, ``maps/head_*.png``
    and ``head.png`` into ``outdir``.

    ``character.glb`` holds the skin (the template's topology and UVs, the baked colour and
    tangent-space normal maps, the 52 + 7 shapes), the eyes, teeth and tongue as meshes of their
    own with the same shapes, and the hair strands rooted on the skin with their Eq. (5.1)
    offsets. ``character.usdz`` holds the same head as one mesh (skin and helpers share the
    atlas: the helpers' painted patches) with the displacement map, the shapes and the strands.

    Parameters
    ----------
    character : lifelike.pipeline.Character
    outdir : path
        Existing or new folder.
    head : Head, optional
        A head already built by :func:`build_head` (default: built here).
    map_size : int
        Texels per side of the baked maps.
    hair_color : (3,) float
        The strands' colour (the photo's hair colour).

    Returns
    -------
    dict of str -> str
        File role -> path relative to ``outdir``.
    """
    from lifelike.io.gltf import GltfTexture, write_glb
    from lifelike.io.scene import CharacterExport, ExtraMesh, MorphTargets
    from lifelike.io.usd import write_usd

    head = head or build_head(character, map_size=map_size)
    out = Path(outdir)
    (out / "maps").mkdir(parents=True, exist_ok=True)
    tf = export_transform(character.landmarks)
    maps = head.maps
    d = maps.displacement
    lo, hi = float(d.min()), float(d.max())
    span = max(hi - lo, 1e-9)
    files = {"head_color": "maps/head_color.png", "head_albedo": "maps/head_albedo.png",
             "head_normal": "maps/head_normal.png", "head_displacement": "maps/head_displacement.png"}
    iris_colour, iris_fraction = _iris(character, head)
    color = _paint_helpers(maps.color, iris_colour, iris_fraction, head.template.patches)
    images = {"head_color": (color, 8), "head_normal": (maps.normal, 8), "head_displacement": ((d - lo) / span, 16),
              "head_albedo": (_paint_helpers(maps.albedo, iris_colour, iris_fraction, head.template.patches), 8)}
    # PNG encoding (zlib, outside the GIL) on two threads; the normal map's PNG also goes into the GLB
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="lifelike-head-png") as pool:
        pending = {k: pool.submit(encode_png, image, bits=bits) for k, (image, bits) in images.items()}
        encoded = {k: future.result() for k, future in pending.items()}
    for key, data in encoded.items():
        (out / files[key]).write_bytes(data)
    sparse = not (character.options is not None and character.options.dense_morphs)
    export = CharacterExport(
        head.parts["skin"], transform=tf, name="head", rig=MorphTargets(head.names, head.deltas[:, head.part_index["skin"]]),
        strands=head.strands, strand_deltas=head.strand_deltas, hair_color=hair_color,
        extra_meshes=tuple(ExtraMesh(name, mesh, head.deltas[:, head.part_index[name]])
                           for name, mesh in head.parts.items() if name != "skin" and mesh.n_vertices),
        extras={"template": "MakeHuman base mesh (CC0, anny 0.6.2)", "displacement_range_m": [lo * tf.scale, hi * tf.scale]},
        base_color=GltfTexture(color, name="head_color", mime_type="image/jpeg"),
        normal_map=GltfTexture(encoded["head_normal"], name="head_normal"), sparse=sparse)
    write_glb(out / "character.glb", export)
    files["glb"] = "character.glb"
    # USD: skin and helpers as one mesh (they share the atlas), with the displacement map
    write_usd(out / "character.usdz", replace(
        export, mesh=head.whole_mesh(), rig=MorphTargets(head.names, head.deltas), extra_meshes=(), extras={},
        base_color=None, normal_map=None, texture_file=out / files["head_color"],
        normal_map_file=out / files["head_normal"], displacement_file=out / files["head_displacement"],
        displacement_scale=span * tf.scale, displacement_bias=lo * tf.scale))
    files["usd"] = "character.usdz"
    head_picture(character, head, out / "head.png", texture=color)
    files["head_png"] = "head.png"
    return files


def head_picture(character, head: Head, path: str | os.PathLike, size: int = 384, texture: np.ndarray | None = None) -> Path:
    """``photo | wrapped head front | side | with smile`` as one PNG, textured with the bake.

    ``texture`` is the colour map to show (default: ``head.maps.color``, helpers unpainted).
    """
    from lifelike.rig.sheet import render_shapes

    v = head.wrap.mesh.vertices
    tri = head.template.mesh.triangles
    centre = v[head.template.part == 0].mean(axis=0)
    side = v - centre
    side = np.column_stack([-side[:, 2], side[:, 1], side[:, 0]]) + centre  # 90 degrees about the y axis
    k = head.names.index("smile") if "smile" in head.names else 0
    smile = v + head.deltas[k] if len(head.names) else v
    shapes = [v, side, smile]
    grey = render_shapes([v, smile], tri, size)
    grey = [grey[0], render_shapes([side], tri, size)[0], grey[1]]
    frames = [v, side, v]  # render_shapes frames each call by its first shape
    panels = [_photo_panel(character, size)]
    for shape, frame, shade in zip(shapes, frames, grey):
        panels.append(_textured(shape, frame, tri, head, shade, size, head.maps.color if texture is None else texture))
    path = Path(path)
    path.write_bytes(encode_png(np.concatenate(panels, axis=1)))
    return path


def _photo_panel(character, size: int) -> np.ndarray:
    pts = character.landmarks.points[:, :2]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, 0.75 * (hi - lo).max()
    photo = character.photo.pixels
    box = [int(max(c[0] - r, 0)), int(max(c[1] - r, 0)), int(min(c[0] + r, photo.shape[1])), int(min(c[1] + r, photo.shape[0]))]
    crop = np.clip(photo[box[1]:box[3], box[0]:box[2]] * 255, 0, 255).astype(np.uint8)
    return np.asarray(Image.fromarray(crop).resize((size, size)))


def _textured(shape: np.ndarray, frame: np.ndarray, tri: np.ndarray, head: Head, shade: np.ndarray, size: int,
              texture: np.ndarray) -> np.ndarray:
    """The grey rendering coloured by ``texture`` (the framing of ``render_shapes``)."""
    from lifelike.render.raster import interpolate, rasterize

    lo, hi = frame[:, :2].min(0), frame[:, :2].max(0)
    pad = 0.12 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    scale = (size - 1) / (hi - lo).max()
    screen = np.column_stack([(shape[:, :2] - (lo + hi) / 2) * scale + (size - 1) / 2, shape[:, 2] * scale])
    frags = rasterize(screen, tri, size, size)
    uv = interpolate(frags, head.uv)
    n = texture.shape[0]
    skin = frags.mask
    col = np.clip(np.rint(uv[..., 0] * n - 0.5), 0, n - 1).astype(np.int64)
    row = np.clip(np.rint((1 - uv[..., 1]) * n - 0.5), 0, n - 1).astype(np.int64)
    rgb = np.repeat(shade[..., None], 3, axis=2) * np.array([0.85, 0.85, 0.85])
    lit = np.clip(shade / max(float(np.percentile(shade[frags.mask], 95)), 1e-6), 0, 1.2)[..., None] if frags.mask.any() else 1.0
    rgb = np.where(skin[..., None], texture[row, col] * lit, rgb)
    rgb[~frags.mask] = 1.0
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
