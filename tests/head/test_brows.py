"""The brows under the glasses' mask: kept or refilled with brow, never left to the skin's fill."""

from __future__ import annotations

import numpy as np


def test_a_rim_across_a_brow_is_refilled_with_brow_the_brows_masked_hairs_kept():
    """Skin with two brown brows (hairs as stripes); the mask covers the lower half of the first brow,
    a blue rim runs inside it, and the whole second brow: the masked hairs of both keep their bytes,
    the rim takes the brow's colour (not blue, not skin), and all of the brows is the skin fill's no more."""
    from lifelike.head.brows import keep_brows
    from lifelike.head.texture import SkinModel

    rng = np.random.default_rng(0)
    h, w = 80, 200
    photo = np.empty((h, w, 3), np.float32)
    photo[:] = (0.85, 0.66, 0.55)
    photo += rng.normal(0, 0.01, (h, w, 1)).astype(np.float32)
    brows = np.zeros((h, w), bool)
    brows[20:36, 20:90] = True
    brows[20:36, 110:180] = True
    hair = brows & (np.arange(w)[None, :] % 3 == 0)
    photo[brows] = (0.45, 0.30, 0.22)
    photo[hair] = (0.30, 0.19, 0.13)
    rim = np.zeros((h, w), bool)
    rim[31:34, 20:90] = True
    photo[rim] = (0.10, 0.15, 0.55)
    hole = np.zeros((h, w), bool)
    hole[28:40, 10:95] = True
    hole[15:40, 105:185] = True
    model = SkinModel.fit(photo, ~brows & ~hole)
    albedo = photo * 1.2
    out, out_albedo, taken = keep_brows(photo, albedo, hole, brows, model, face=400.0)
    first = brows & (np.arange(w)[None, :] < 100)
    assert np.array_equal(taken, hole & brows)
    kept = hole & brows & ~rim
    assert np.array_equal(out[kept], photo[kept]) and np.array_equal(out_albedo[kept], albedo[kept])
    brow_colour = np.median(photo[first & ~hole], axis=0)
    assert np.abs(out[rim] - brow_colour).max(axis=1).mean() < 0.08, out[rim].mean(axis=0)
    assert np.array_equal(out[~rim], photo[~rim])
