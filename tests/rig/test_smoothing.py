import numpy as np

from lifelike.rig.smoothing import TVSmoother


def _grid(n):
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, c, d], 1), np.stack([a, d, b], 1)])


def test_tv_removes_noise_but_keeps_a_step_and_the_landmarks():
    n = 40
    tris = _grid(n)
    yy, xx = np.mgrid[0:n, 0:n]
    step = np.where(xx.ravel() < n // 2, 0.0, 1.0)
    clean = np.stack([np.zeros(n * n), step, np.zeros(n * n)], axis=1)
    rng = np.random.default_rng(3)
    noisy = clean + rng.normal(0, 0.03, clean.shape)
    fixed = np.array([5, 700])
    sm = TVSmoother(tris, n * n, iterations=6, sweeps=2, data_weight=0.5, fixed=fixed)
    out = sm.smooth(noisy)
    assert np.abs(out - clean).mean() < 0.6 * np.abs(noisy - clean).mean()
    # The step survives: columns either side keep their levels.
    left = out[(xx.ravel() == n // 2 - 1), 1].mean()
    right = out[(xx.ravel() == n // 2), 1].mean()
    assert right - left > 0.85
    assert np.array_equal(out[fixed], noisy[fixed])


def test_region_mode_leaves_the_rest_untouched():
    n = 20
    tris = _grid(n)
    rng = np.random.default_rng(4)
    d = rng.normal(size=(3, n * n, 3))
    region = np.zeros(n * n, bool)
    region[[45, 46, 47]] = True
    out = TVSmoother(tris, n * n, region=region).smooth(d)
    changed = np.any(out != d, axis=(0, 2))
    assert changed[region].all() and not changed[~region].any()
