"""A beard hanging below the chin: hair texture told from cloth, the silhouette cut where it spreads
like clothes, strands that fill the silhouette down to its edge and leave the skin; a short beard
over a dark sweater does not hang."""

from __future__ import annotations

import numpy as np

from lifelike.hair.hanging import HangingBeard, _connected_below, _energy_floor, _repeats, _tensor, hanging_strands


def _lines(shape, rng, angle=np.pi / 2, n=400, length=60.0, ground=0.5, ink=0.2):
    """Fine lines of grey ``ink`` at ``angle`` (image radians) on grey ``ground``, plus the ground's noise."""
    import cv2

    img = np.full(shape, ground, np.float32) + rng.normal(0, 0.01, shape).astype(np.float32)
    h, w = shape
    for _ in range(n):
        x, y = rng.uniform(0, w), rng.uniform(0, h)
        dx, dy = length * np.cos(angle), length * np.sin(angle)
        cv2.line(img, (int(x), int(y)), (int(x + dx), int(y + dy)), ink, 1, cv2.LINE_AA)
    return img


def test_hair_texture_is_coherent_and_cloth_is_not():
    rng = np.random.default_rng(0)
    hair = _lines((120, 120), rng)
    coh, direction, energy = _tensor(hair, 4.0)
    inner = (slice(20, 100), slice(20, 100))
    assert np.median(coh[inner]) > 0.5
    err = np.abs((direction[inner] - np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2)
    assert np.median(err) < np.deg2rad(10)
    # Cloth: soft folds (low frequency, strongly oriented) and a fine isotropic weave.
    xx = np.indices((120, 120))[1]
    cloth = (0.5 + 0.05 * np.sin(xx / 6.0) + rng.normal(0, 0.01, (120, 120))).astype(np.float32)
    coh_c, _, energy_c = _tensor(cloth, 4.0)
    assert np.median(coh_c[inner]) < 0.2
    assert np.median(energy_c[inner]) < 0.2 * np.median(energy[inner])


def test_a_dark_beard_over_a_dark_sweater_is_hair_by_its_coherence_not_its_energy():
    rng = np.random.default_rng(1)
    # Left half: dark hairs (0.09) over a sweater of nearly their grey (0.12) with its weave; right: the sweater.
    img = _lines((120, 240), rng, ground=0.12, ink=0.09)
    img[:, 120:] = 0.12 + rng.normal(0, 0.01, (120, 120)).astype(np.float32)
    chin = _lines((120, 120), rng)  # the chin's short hairs over skin
    coh, _, energy = _tensor(img, 4.0)
    coh_chin, _, energy_chin = _tensor(chin, 4.0)
    beard, cloth = (slice(20, 100), slice(20, 100)), (slice(20, 100), slice(140, 220))
    # As coherent as the chin's hair, the cloth not at all ...
    assert np.median(coh[beard]) > 0.6 * np.median(coh_chin) and np.median(coh[cloth]) < 0.1
    # ... but with a fraction of the chin's ridge energy: a floor from the chin would drop it.
    assert np.median(energy[beard]) < 0.05 * np.median(energy_chin)
    least = _energy_floor(energy[cloth].ravel(), energy[beard].ravel(), 0.5, 0.1)
    assert np.mean(energy[beard] >= least) > 0.9
    # A strong beard sets its own floor: the weave beside it does not pass.
    strong = _lines((120, 240), rng, ground=0.12, ink=0.8)
    strong[:, 120:] = img[:, 120:]
    _, _, energy_s = _tensor(strong, 4.0)
    least = _energy_floor(energy_s[cloth].ravel(), energy_s[beard].ravel(), 0.5, 0.1)
    assert np.mean(energy_s[beard] >= least) > 0.9 and np.mean(energy_s[:, 160:][20:100] >= least) < 0.05
    assert _energy_floor(np.zeros(0), energy[beard].ravel(), 0.5, 0.1) == np.inf


def _wavy(shape, rng, n=300, ground=0.5, ink=0.2):
    """Hair: downward strands that wave (0.6 px per px of drift at most) and end, on ``ground``."""
    import cv2

    img = np.full(shape, ground, np.float32) + rng.normal(0, 0.01, shape).astype(np.float32)
    h, w = shape
    for _ in range(n):
        x, y0, y1 = rng.uniform(0, w), rng.uniform(-40, h), rng.uniform(30, 90)
        y = np.linspace(y0, y0 + y1, 30)
        xs = x + 4 * np.sin(2 * np.pi * (y / rng.uniform(30, 60) + rng.uniform()))
        cv2.polylines(img, [np.round(np.column_stack([xs, y])).astype(np.int32)], False, ink, 1, cv2.LINE_AA)
    return img


def test_cloth_stripes_and_ribs_repeat_along_their_ridges_and_hair_does_not():
    rng = np.random.default_rng(3)
    xx = np.indices((160, 160))[1]
    noise = rng.normal(0, 0.01, (160, 160))
    stripes = (0.6 * (1 + 0.25 * (np.sin(2 * np.pi * xx / 14.0) > 0.6)) + noise).astype(np.float32)
    ribs = (0.15 * (1 + 0.3 * np.sin(2 * np.pi * xx / 5.0)) + noise).astype(np.float32)
    hair = _wavy((160, 160), rng)
    inner = (slice(30, 130), slice(30, 130))
    for cloth in (stripes, ribs):
        coh, direction, _ = _tensor(cloth, 4.0)
        assert np.median(coh[inner]) > 0.5  # as coherent as hair: coherence alone cannot tell them
        assert np.median(_repeats(cloth, direction, 12.0, 4.0)[inner]) > 0.8
    coh, direction, _ = _tensor(hair, 4.0)
    assert np.median(coh[inner]) > 0.3
    rep = _repeats(hair, direction, 12.0, 4.0)[inner]
    assert np.median(rep) < 0.2 and np.mean(rep > 0.5) < 0.05
    # The same hair drawn over the stripes is still hair where it covers them.
    over = np.minimum(stripes, _wavy((160, 160), np.random.default_rng(4), n=900, ground=1.0, ink=0.3))
    coh, direction, _ = _tensor(over, 4.0)
    assert np.median(_repeats(over, direction, 12.0, 4.0)[inner]) < 0.5


def test_the_silhouette_ends_where_it_spreads_like_clothes():
    h, w = 200, 160
    seed = np.zeros((h, w), bool)
    seed[20:40, 50:110] = True
    zone = np.zeros((h, w), bool)
    zone[:40, 20:140] = True
    yy, xx = np.indices((h, w))
    half = 30 - 15 * np.clip((yy - 40) / 100.0, 0, 1)
    beard = (np.abs(xx - 80) < half) & (yy < 140)
    shirt = yy >= 120  # the whole width from row 120: clothes touching the beard
    mask = _connected_below(seed | beard | shirt, seed, zone, 1.15, 100.0, 120.0, (75, 85))
    rows = np.nonzero(mask.any(axis=1))[0]
    assert 110 <= rows.max() < 120  # down to the shirt, not into it
    assert not mask[:, :20].any() and not mask[:, 140:].any()
    # Without the shirt the beard's own tapering edge is kept to its end.
    mask = _connected_below(seed | beard, seed, zone, 1.15, 100.0, 120.0, (75, 85))
    assert np.nonzero(mask.any(axis=1))[0].max() == 139


def _flat(xy):
    n = len(xy)
    roots = np.column_stack([xy, np.zeros(n)])
    return roots, np.tile([0.0, 0.0, -1.0], (n, 1)), np.ones(n, bool)


def test_strands_fill_the_silhouette_down_to_its_edge_and_leave_the_skin():
    h, w = 200, 160
    yy, xx = np.indices((h, w))
    mask = (np.abs(xx - 80) < 30) & (yy > 10) & (yy < 180)
    beard = HangingBeard(mask=mask, origin=np.array([100.0, 50.0]), scale=2.0,
                         direction=np.full((h, w), np.pi / 2), top=50.0 + 2 * 40, length=2.0 * 140)
    s = hanging_strands(beard, _flat, np.random.default_rng(0), width=1.0, face=400.0)
    assert s.n_strands > 50
    pts = s.points()
    tips = pts[:, -1]
    # Tips near the silhouette's lower edge (photo row 50 + 2 * 180 = 410), roots above the zone's edge.
    assert np.median(tips[:, 1]) > 380 and tips[:, 1].max() < 420
    assert np.all(s.roots[:, 1] <= beard.top + 1e-9)
    inside = np.abs((pts[..., 0] - 100) / 2 - 80) < 31
    assert inside.mean() > 0.95
    # Volume: the strands leave the skin toward the camera, more with the length.
    depth = -(pts[..., 2] - pts[:, :1, 2])
    assert np.all(depth[:, -1] > depth[:, pts.shape[1] // 2]) and np.median(depth[:, -1]) > 0.1 * s.length.min()


def test_a_short_beard_over_a_dark_sweater_does_not_hang():
    from lifelike.face.landmarks import detect_landmarks
    from lifelike.face.regions import face_masks
    from lifelike.hair.hanging import hanging_beard
    from lifelike.hair.pipeline import detect_hairs
    from lifelike.io.images import load_photo
    from tests.shared_data import PHOTOS, shared

    photo = load_photo(shared(PHOTOS / "033.jpg"))
    lm = detect_landmarks(photo)
    det = detect_hairs(photo.pixels, lm, face_masks(lm, (photo.height, photo.width)))
    assert det.facial_hair.regions["chin"].hair
    # The sweater is in the chin's hair colour, but not hair: no silhouette hangs below the zone.
    assert hanging_beard(photo.pixels, lm, det.facial_hair, det.zones.label, scale=det.maps.scale) is None
    found = hanging_beard(photo.pixels, lm, det.facial_hair, det.zones.label, scale=det.maps.scale, min_length=0.0)
    assert found is None or found.length < 0.02 * lm.face_size
