"""Further realism (section 3.7): Eq. (3.15), densification, Eq. (3.16) variations, wrinkle blobs."""

import numpy as np

from lifelike.hair.realism import StrandSet, density_deficit, densify, projection_mask, remove_wrinkle_blobs, vary


def _set(roots_xy, direction=(0.0, 1.0, 0.0), length=10.0):
    s = len(roots_xy)
    roots = np.column_stack([np.asarray(roots_xy, float), np.zeros(s)])
    normals = np.tile([0.0, 0.0, -1.0], (s, 1))
    d = np.tile(np.asarray(direction, float), (s, 1))
    f = np.full(s, 1.0)
    return StrandSet(roots, normals, d, f * length, f, 0 * f, 0 * f, 0 * f, np.zeros(s, np.int64), np.zeros(s, bool))


def test_density_deficit_equation():
    hair = np.zeros((20, 20), bool)
    proj = np.zeros((20, 20), bool)
    hair[5, 3:12] = True          # 9 hair pixels
    proj[5, 3:6] = True           # 3 covered; x = 6, 7 within 2 px of a strand; 8..11 uncovered
    proj[15, 15] = True           # 1 strand pixel on bare skin
    assert density_deficit(hair, proj) == 4 - 1
    assert density_deficit(hair, hair) == 0


def test_densify_fills_uncovered_hair_and_stops():
    hair = np.zeros((60, 60), bool)
    for x in range(5, 56, 3):
        hair[10:21, x] = True      # 17 vertical hairs, 10 px long
    start = _set([(5, 10), (8, 10), (11, 10)])
    rng = np.random.default_rng(0)

    def attach(uv):
        roots = np.column_stack([uv, np.zeros(len(uv))])
        return roots, np.tile([0.0, 0.0, -1.0], (len(uv), 1)), np.ones(len(uv), bool)

    out = densify(start, hair, lambda xy: xy, attach, lambda uv: np.zeros(len(uv), np.int64), rng, max_rounds=20,
                  max_added_fraction=10.0)
    assert out.n_strands > start.n_strands
    assert out.added.sum() == out.n_strands - start.n_strands
    # New hairs average their neighbours: same direction and length.
    np.testing.assert_allclose(out.direction[out.added], [[0, 1, 0]] * int(out.added.sum()), atol=1e-12)
    proj = projection_mask(out.points()[..., :2], hair.shape)
    assert (hair & proj).sum() > 0.6 * hair.sum()


def test_variations_are_seeded_and_small():
    s = _set([(i, 0) for i in range(50)])
    a = vary(s, np.random.default_rng(4))
    b = vary(s, np.random.default_rng(4))
    c = vary(s, np.random.default_rng(5))
    np.testing.assert_array_equal(a.direction, b.direction)
    assert not np.array_equal(a.direction, c.direction)
    assert np.all(np.abs(a.length / s.length - 1) <= 0.05)
    ang = np.rad2deg(np.arccos(np.clip(np.sum(a.direction * s.direction, axis=1), -1, 1)))
    assert ang.max() < 2.0 and ang.max() > 0.1
    np.testing.assert_allclose(np.linalg.norm(a.direction, axis=1), 1.0)


def test_wrinkle_blobs_removed_hair_kept():
    hair = np.zeros((60, 60), bool)
    hair[5, 2:20] = True           # lies on a wrinkle (a furrow's band)
    hair[20, 2:20] = True          # a hair
    hair[45, 5:25] = True          # a hair inside a broad "adjusted" area of the wrinkle map
    wr = np.zeros_like(hair)
    wr[4:7, 0:25] = True
    wr[30:60, 0:60] = True
    out = remove_wrinkle_blobs(hair, wr)
    assert not out[5].any() and out[20].sum() == 18 and out[45].sum() == 20


def test_reposed_moves_and_turns_strands_rigidly():
    s = _set([(0, 0), (5, 5)])
    c, sn = np.cos(0.3), np.sin(0.3)
    rot = np.tile([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]], (2, 1, 1))
    moved = s.reposed(np.array([[1.0, 2, 3], [0, 0, 0]]), rot)
    before, after = s.points(), moved.points()
    rel_b = before - before[:, :1]
    rel_a = after - after[:, :1]
    np.testing.assert_allclose(after[:, 0], s.roots + [[1, 2, 3], [0, 0, 0]])
    # Straight strands: the shape turns with the root's triangle (gravity 0 here).
    np.testing.assert_allclose(rel_a, np.einsum("ij,skj->ski", rot[0], rel_b), atol=1e-9)


def test_added_hairs_are_centred_on_their_pixel_and_lie_on_hair():
    hair = np.zeros((60, 60), bool)
    for x in range(5, 56, 3):
        hair[10:31, x] = True      # 17 vertical hairs, 20 px long
    start = _set([(5, 10), (8, 10), (11, 10)], length=20.0)

    def attach(uv):
        roots = np.column_stack([uv, np.zeros(len(uv))])
        return roots, np.tile([0.0, 0.0, -1.0], (len(uv), 1)), np.ones(len(uv), bool)

    def grown(**kw):
        out = densify(start, hair, lambda xy: xy, attach, lambda uv: np.zeros(len(uv), np.int64),
                      np.random.default_rng(0), max_rounds=20, max_added_fraction=10.0, **kw)
        return out.points()[out.added][..., 1]

    # Grown from a random hair pixel, a hair runs past the hair's tip (row 30); centred on it, and
    # kept only when most of it lies on hair, it does not.
    from_pixel = grown(centre=0.0, min_on_hair=0.0)
    centred = grown()
    assert from_pixel.size and centred.size
    assert np.mean(from_pixel > 32) > 0.2
    assert np.mean(centred > 32) < 0.5 * np.mean(from_pixel > 32)
    assert np.mean((centred >= 8) & (centred <= 32)) >= 0.7
