"""The head's clean texture: what is not skin is left out or inpainted, and a hair cap on the scalp."""

from __future__ import annotations

import numpy as np

from lifelike.head.bake import bake_maps, mirror_vertices
from lifelike.head.texture import SkinModel, hair_cap_shading, hair_colour, scalp_weights
from lifelike.io.units import export_transform
from lifelike.types import Mesh
from shared_data import PHOTOS, shared

from tests.head.test_head import SIZE, _place, _scene


def test_scalp_weights_cap_the_crown_not_the_face_ears_or_neck(template):
    v = template.mesh.vertices[template.part == 0]
    w = scalp_weights(template, v)
    lm = template.landmarks
    crown = np.argmax(v[:, 1])
    back = np.argmin(v[:, 2] - 0.1 * v[:, 1])  # the back of the skull
    assert w[crown] == 1 and w[back] > 0.9
    for k in (8, 30, 36, 45, 48, 19):  # chin, nose tip, eye corners, mouth corner, brow
        nearest = np.argmin(np.linalg.norm(v - lm[k], axis=1))
        assert w[nearest] == 0, k
    # the ears: what sticks out farthest between the nose base and the brows
    band = (v[:, 1] > lm[33, 1]) & (v[:, 1] < lm[19, 1])
    ears = band & (np.abs(v[:, 0]) > 0.95 * np.abs(v[band, 0]).max())
    assert ears.sum() > 10 and w[ears].max() < 0.05
    neck = v[:, 1] < lm[8, 1] - 0.02  # well below the chin, front and back
    assert w[neck].max() == 0


def test_the_hair_cap_is_streaked_across_the_strands_and_lit_from_above(template):
    """Round the head (across the meridians the strands follow) the lightness varies strand by
    strand; along a meridian it changes slowly; the crown is lighter than the nape; the median
    stays 1, so the cap keeps the photo's hair colour."""
    skin = template.mesh.vertices[template.part == 0]
    centre = 0.5 * (skin.min(axis=0) + skin.max(axis=0))
    radius = 0.5 * float(skin[:, 2].max() - skin[:, 2].min())
    angles = np.linspace(-np.pi, np.pi, 2000, endpoint=False)
    height = centre[1] + 0.5 * (skin[:, 1].max() - centre[1])
    ring = np.column_stack([centre[0] + radius * np.sin(angles), np.full_like(angles, height),
                            centre[2] + radius * np.cos(angles)])
    across = hair_cap_shading(ring, template)
    heights = np.linspace(template.landmarks[33, 1], skin[:, 1].max(), 2000)
    meridian = np.column_stack([np.full_like(heights, centre[0]), heights, np.full_like(heights, centre[2] - radius)])
    along = hair_cap_shading(meridian, template)
    assert abs(np.median(across) - 1) < 0.03 and across.std() > 0.03
    assert np.abs(np.diff(across)).mean() > 5 * np.abs(np.diff(along)).mean()  # streaks run along the meridians
    assert along[-1] > along[0] + 0.1  # the crown lighter than the nape


def test_bake_reads_no_excluded_pixel_and_fills_the_scalp_with_the_cap(template):
    """A magenta blotch on the photo, marked not-skin, leaves no magenta texel; the unseen crown
    takes the cap's colour and the seen face keeps the photo's."""
    placed, _, _ = _place(template)
    surface, landmarks = _scene(template, placed)
    keep = np.flatnonzero(template.part == 0)
    remap = np.full(len(placed), -1)
    remap[keep] = np.arange(keep.size)
    skin = Mesh(placed[keep], remap[template.skin_triangles], uv=template.mesh.uv[keep])
    photo = np.full((SIZE, SIZE, 3), 0.5, np.float32)
    photo[surface.mask] = (0.8, 0.6, 0.5)
    ys, xs = np.nonzero(surface.mask)
    blotch = np.zeros(surface.mask.shape, bool)
    cy, cx = int(np.percentile(ys, 30)), int(np.median(xs))
    blotch[cy - 12:cy + 12, cx - 30:cx + 30] = True  # across the forehead
    photo[blotch] = (1.0, 0.0, 1.0)
    cap = np.array([0.2, 0.1, 0.05], np.float32)
    weights = scalp_weights(template, template.mesh.vertices[keep])
    maps = bake_maps(skin, mirror_vertices(template.mesh.vertices[keep]), surface, photo, photo,
                     export_transform(landmarks), size=256, exclude=blotch, scalp=(weights, cap, cap))
    colour = maps.color[maps.covered]
    magenta = (colour[:, 0] > 0.7) & (colour[:, 1] < 0.4) & (colour[:, 2] > 0.7)
    assert magenta.sum() == 0
    # the back of the skull: the cap's colour; the seen face: the photo's skin
    from lifelike.head.bake import texel_samples

    samples = texel_samples(skin, 256)
    w_texel = samples.interpolate(weights[:, None])[:, 0]
    texels = maps.color[samples.rows, samples.cols]
    behind = samples.interpolate(skin.vertices)[:, 2] > skin.vertices[:, 2].mean()  # the back half: unseen
    assert np.abs(np.median(texels[(w_texel > 0.99) & behind], axis=0) - cap).max() < 0.05
    face = maps.seen[samples.rows, samples.cols] & (w_texel == 0)
    assert np.abs(np.median(texels[face], axis=0) - (0.8, 0.6, 0.5)).max() < 0.05


def test_skin_model_separates_skin_from_hair_and_background():
    rng = np.random.default_rng(0)
    skin = np.clip(rng.normal((0.8, 0.6, 0.5), 0.03, (400, 3)), 0, 1)
    shade = rng.uniform(0.6, 1.0, (400, 1))  # shading changes lightness, not the colour
    model = SkinModel.fit((skin * shade).reshape(20, 20, 3).astype(np.float32), np.ones((20, 20), bool))
    assert np.percentile(model.distance(skin * shade), 99) < 4  # the threshold clean_texture uses
    hair = np.array([[0.12, 0.09, 0.07], [0.9, 0.9, 0.88], [0.2, 0.5, 0.2], [0.3, 0.4, 0.8]])
    assert (model.distance(hair) > 4).all()
    # a bald forehead reads as skin above the face, dark hair as hair
    from lifelike.types import Landmarks

    points = np.zeros((478, 3))
    points[10] = (50, 40, 0)
    points[152] = (50, 90, 0)
    points[:, :2] += rng.uniform(-1, 1, (478, 2))
    points[10, :2], points[152, :2] = (50, 40), (50, 90)
    landmarks = Landmarks(points=points, box=np.array([20.0, 30, 80, 95]), confidence=1.0)
    bald = np.full((100, 100, 3), (0.8, 0.6, 0.5), np.float32)
    assert hair_colour(bald, bald, landmarks, model) == (None, None)
    haired = bald.copy()
    haired[:36] = (0.12, 0.09, 0.07)
    haired[:10] = (0.95, 0.95, 0.95)  # a white wall above the hair
    colour, _ = hair_colour(haired, haired, landmarks, model)
    assert colour is not None and np.abs(colour - (0.12, 0.09, 0.07)).max() < 0.01
    # hair cut so short that the band above the forehead sees the wall: not white hair
    walled = bald.copy()
    walled[:36] = (0.95, 0.95, 0.95)
    assert hair_colour(walled, walled, landmarks, model) == (None, None)


def test_sunglasses_and_frames_are_inpainted_from_the_skin():
    """038 wears dark sunglasses: after cleaning, the lenses are the skin's brightness."""
    import cv2

    from lifelike.head.texture import clean_texture
    from lifelike.io.images import photo_from_array
    from lifelike.pipeline import ReconstructOptions, reconstruct

    image = cv2.imread(str(shared(PHOTOS / "038.jpg")))[:, :, ::-1]
    image = cv2.resize(image, (500, 500), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    character = reconstruct(photo_from_array(image), ReconstructOptions(wrinkles=False, expressions=None, head=False))
    clean = clean_texture(character)
    assert clean.glasses is not None and (clean.glasses & character.masks.eyes).sum() > 0.9 * character.masks.eyes.sum()
    value = lambda img: img.max(axis=2)  # noqa: E731
    skin = np.median(value(image)[character.masks.face & ~clean.glasses])
    assert np.median(value(image)[character.masks.eyes]) < 0.3 * skin  # the lenses were dark
    assert np.median(value(clean.photo)[clean.glasses]) > 0.6 * skin


def test_a_gradient_sunglass_lens_is_one_lens_up_to_its_frame():
    """A lens dark at the top and light at the bottom (darker than the skin all over) that reaches
    more than an eye width above the eye: the whole lens is glasses, the skin round it is not."""
    from types import SimpleNamespace

    from lifelike.head.texture import _dark_lenses

    h, w = 300, 400
    yy, xx = np.mgrid[0:h, 0:w]
    photo = np.full((h, w, 3), 0.8, np.float32)  # skin
    eye = ((xx - 200) / 30.0) ** 2 + ((yy - 170) / 8.0) ** 2 <= 1
    lens = ((xx - 200) / 60.0) ** 2 + ((yy - 140) / 60.0) ** 2 <= 1  # its top 90 px above the eye
    # 0.1 at the top, 0.35 across the eye, 0.55 at the bottom (the skin: 0.8)
    shade = np.where(yy < 175, 0.1 + 0.25 * (yy - 80) / 95.0, 0.35 + 0.2 * (yy - 175) / 25.0)
    photo[lens] = shade[lens, None]
    points = np.zeros((478, 3))
    points[[33, 263], 0], points[[133, 362], 0] = 170, 230  # both "eyes" 60 px wide: one lens here
    points[:, 1] = 170
    masks = SimpleNamespace(face=np.ones((h, w), bool), eyes=eye, brows=np.zeros((h, w), bool))
    frames = np.zeros((h, w), bool)
    found = _dark_lenses(photo, frames, masks, SimpleNamespace(points=points))
    assert found[lens].mean() > 0.97
    assert not found[~lens & (np.hypot(xx - 200, yy - 140) > 70)].any()


def test_frame_pixels_the_detector_missed_join_the_glasses_not_the_brows_eyes_or_a_stray_mark():
    """A dark ring (a lens's frame, a ninth of the face wide) of which the detector missed the
    right quarter: that quarter joins the mask; a brow touching the frame, the eye inside it and
    a dark mark apart stay out."""
    from types import SimpleNamespace

    from lifelike.head.texture import _frame_remains

    h = w = 200
    rng = np.random.default_rng(0)
    photo = np.clip(np.array([0.8, 0.6, 0.5]) + rng.normal(0, 0.01, (h, w, 3)), 0, 1).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(yy - 100, xx - 100)
    ring = (r > 30) & (r < 34)
    eye = r < 8
    brow = (np.abs(yy - 64) < 4) & (np.abs(xx - 100) < 25)
    mark = np.hypot(yy - 150, xx - 100) < 5  # within reach of the frame, not touching it
    photo[ring | eye | brow | mark] = 0.1
    skin = np.ones((h, w), bool)
    model = SkinModel.fit(photo, skin & ~ring & ~eye & ~brow & ~mark)
    masks = SimpleNamespace(face=skin, eyes=eye, brows=brow)
    missed = ring & (np.abs(np.arctan2(yy - 100, xx - 100)) < np.pi / 4)
    found = _frame_remains(photo, ring & ~missed, model, masks, face=600.0, threshold=4.0)
    assert found[missed].mean() > 0.95
    assert not found[brow].any() and not found[eye].any() and not found[mark].any()


def test_a_thin_rim_near_the_skin_colour_joins_the_glasses_pores_and_the_eye_do_not():
    """A lens's rim a little lighter than the skin (a light-brown frame): the arc the mask covers
    not, apart from it, joins by its ridge; a pore-sized mark and the eye stay out."""
    from types import SimpleNamespace

    from lifelike.head.texture import _frame_ridges

    h = w = 200
    rng = np.random.default_rng(1)
    photo = np.clip(np.array([0.8, 0.6, 0.5]) + rng.normal(0, 0.01, (h, w, 3)), 0, 1).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    r, a = np.hypot(yy - 100, xx - 100), np.arctan2(yy - 100, xx - 100)
    ring = (r > 30) & (r < 33)
    eye = r < 8
    pore = np.hypot(yy - 100, xx - 140) < 2
    photo[ring | pore] += 0.12
    photo[eye] = 0.1
    points = np.zeros((478, 2))
    points[133], points[362] = (40, 0), (40, 0)
    landmarks = SimpleNamespace(points=points, face_size=200.0)
    masks = SimpleNamespace(face=np.ones((h, w), bool), eyes=eye, brows=np.zeros((h, w), bool))
    missed = ring & (a > np.pi / 4) & (a < 3 * np.pi / 4)
    found = _frame_ridges(photo, ring & (a < 0), masks, landmarks)
    assert found[missed].mean() > 0.9
    assert not found[pore].any() and not found[eye].any()


def test_the_glasses_fill_reads_no_colour_beyond_the_face():
    """A glasses patch touching a blue wall beyond the face is filled with the skin's colour: the
    wall is not among the pixels the fill reads (``_fill_glasses`` leaves ``foreign`` out of them)."""
    from lifelike.head.fill import fill_skin_box

    image = np.full((60, 60, 3), (0.8, 0.6, 0.5), np.float32)
    image[:, 40:] = (0.2, 0.4, 0.9)
    mask = np.zeros((60, 60), bool)
    mask[20:40, 25:40] = True
    foreign = np.zeros((60, 60), bool)
    foreign[:, 40:] = True
    (out,) = fill_skin_box([image], mask, ~mask & ~foreign, 10, grain_sigma=1.0, band=4.0)
    assert np.abs(out[mask] - (0.8, 0.6, 0.5)).max() < 0.02
    assert np.array_equal(out[~mask], image[~mask])
    (read_all,) = fill_skin_box([image], mask, ~mask, 10, grain_sigma=1.0, band=4.0)
    assert np.abs(read_all[mask][:, 2] - 0.5).max() > 0.1  # reading the wall: its blue


def _grainy_skin(size: int = 96) -> np.ndarray:
    """Skin of one colour with a fine grain (a fixed noise, blurred to pore size)."""
    import cv2

    noise = np.random.default_rng(0).normal(0.0, 0.06, (size, size)).astype(np.float32)
    grain = cv2.GaussianBlur(noise, (0, 0), 1.0)
    return np.clip(np.array((0.75, 0.55, 0.45), np.float32) + grain[..., None], 0, 1).astype(np.float32)


def _band_std(image: np.ndarray, where: np.ndarray) -> float:
    import cv2

    g = image.mean(axis=2)
    return float((cv2.GaussianBlur(g, (0, 0), 1.0) - cv2.GaussianBlur(g, (0, 0), 4.0))[where].std())


def test_the_glasses_fill_has_the_skins_colour_and_grain_not_a_lens_glare():
    """A hole in grainy skin, a lens's glare (pale, not skin) at its border: the fill takes the
    skin's mean colour, not the glare's, and keeps most of the skin's grain; same bytes twice."""
    from lifelike.head.fill import fill_skin_box

    image = _grainy_skin()
    hole = np.zeros(image.shape[:2], bool)
    hole[30:66, 24:72] = True
    glare = np.zeros_like(hole)
    glare[26:30, 24:72] = True
    image[glare] = 0.97
    skin = ~hole & ~glare
    out, again = (fill_skin_box([image], hole, skin, pad=20, grain_sigma=3.0, band=8.0)[0] for _ in range(2))
    assert np.array_equal(out, again)
    assert np.array_equal(out[~hole], image[~hole])
    assert np.abs(out[hole].mean(axis=0) - image[skin].mean(axis=0)).max() < 0.02
    inner = np.zeros_like(hole)
    inner[34:62, 28:68] = True
    assert _band_std(out, inner) > 0.6 * _band_std(image, skin)


def test_the_glasses_fill_follows_the_lightings_shading_within_the_skins_own_spread():
    """Skin of one albedo under a shading that darkens toward a socket in the hole's middle (and is
    lighter above than below, like a lit forehead over the cheeks): given the shading, the fill
    darkens toward the socket as the true skin does, but by no more than the skin round the hole
    spreads (a coarse surface's socket may be deeper than the face's); unlimited, it is as dark as
    the truth; the ring's mean alone (no shading) is lighter."""
    from lifelike.head.fill import fill_skin_box

    h = w = 120
    yy, xx = np.mgrid[0:h, 0:w]
    shade = 1.0 - 0.35 * np.exp(-((yy - 60) ** 2 + (xx - 60) ** 2) / (2 * 18.0 ** 2)) + 0.15 * (60 - yy) / 60
    shade = np.repeat(shade[..., None], 3, axis=2).astype(np.float32)
    albedo = np.array((0.7, 0.5, 0.4), np.float32)
    image = _grainy_skin(h) - np.array((0.75, 0.55, 0.45), np.float32) + albedo  # the grain on the albedo
    image = np.clip(image * shade, 0, 1).astype(np.float32)
    hole = (np.abs(yy - 60) < 24) & (np.abs(xx - 60) < 30)
    truth = albedo * shade
    kw = dict(grain_sigma=3.0, band=8.0, ramp=1e-6)  # no grain ramp: the grain's own spread is the ring's
    (shaded,) = fill_skin_box([image], hole, ~hole, 20, shades=[shade], **kw)
    (free,) = fill_skin_box([image], hole, ~hole, 20, shades=[shade], shade_limit=None, **kw)
    (flat,) = fill_skin_box([image], hole, ~hole, 20, **kw)
    core = (np.abs(yy - 60) < 8) & (np.abs(xx - 60) < 8)
    assert np.abs(free[core].mean(axis=0) - truth[core].mean(axis=0)).max() < 0.03
    assert (flat[core].mean(axis=0) - truth[core].mean(axis=0)).min() > 0.1  # the ring's mean: lighter
    ring = image[~hole & (np.abs(yy - 60) < 44) & (np.abs(xx - 60) < 50)]
    spread = 1.4826 * np.median(np.abs(ring - np.median(ring, axis=0)), axis=0)
    darker = flat[core].mean(axis=0) - shaded[core].mean(axis=0)
    assert (darker > 0.5 * spread).all() and (darker < spread + 0.03).all(), (darker, spread)
    assert np.array_equal(free[~hole], image[~hole]) and np.array_equal(shaded[~hole], image[~hole])
