"""The weight solve's noise whitening: structured landmark noise (a head turn the detector does not
follow rigidly) must not be read as an expression."""

import numpy as np
import pytest

from lifelike.video.weights import noise_whitener, solve_weights


def _scene(rng, f=60, k=10, m=120, r=3):
    basis = rng.normal(size=(k, m, 3)) * 0.01
    t = np.linspace(0, 1, f)
    truth = np.clip(np.stack([np.sin(np.pi * (t * (j % 3 + 1) + j / k)) for j in range(k)], 1), 0, 1)
    # Noise directions that overlap the first channels (as a head turn overlaps a frown), with
    # per-frame amplitudes several times a channel's own signal.
    modes = 0.6 * basis[:r] + rng.normal(size=(r, m, 3)) * 0.01
    coeff = rng.normal(size=(f, r)) * 1.5
    targets = np.einsum("fk,kmi->fmi", truth, basis) + np.einsum("fr,rmi->fmi", coeff, modes)
    targets += rng.normal(scale=5e-4, size=targets.shape)
    samples = np.einsum("nr,rmi->nmi", rng.normal(size=(24, r)) * 1.5, modes)  # calibration draws
    return basis, truth, targets, samples


def test_whitening_separates_structured_noise_from_expressions():
    basis, truth, targets, samples = _scene(np.random.default_rng(0))
    plain = solve_weights(basis, targets, smoothness=0.05)
    white = solve_weights(basis, targets, smoothness=0.05, nuisance=samples)
    err_plain = np.abs(plain - truth).mean()
    err_white = np.abs(white - truth).mean()
    assert err_plain > 0.1  # the noise is strong enough to ruin the plain solve
    assert err_white < 0.05 and err_white < 0.3 * err_plain
    corr = [np.corrcoef(white[:, j], truth[:, j])[0, 1] for j in range(3)]  # the overlapped channels
    assert min(corr) > 0.9


def test_whitening_per_frame_samples_match_shared_ones():
    basis, _, targets, samples = _scene(np.random.default_rng(1), f=20)
    shared = solve_weights(basis, targets, nuisance=samples)
    per_frame = solve_weights(np.broadcast_to(basis, (20,) + basis.shape), targets,
                              nuisance=np.broadcast_to(samples, (20,) + samples.shape))
    np.testing.assert_allclose(per_frame, shared, atol=1e-4)


def test_noise_whitener_shrinks_sample_directions_only():
    rng = np.random.default_rng(2)
    samples = rng.normal(size=(8, 2)) @ rng.normal(size=(2, 50))  # rank 2
    directions, shrink = noise_whitener(samples, floor=0.01)
    assert directions.shape == (1, 8, 50) and shrink.shape == (1, 8)
    assert shrink[0, :2].min() > 0.9 and shrink[0, 2:].max() < 1e-6  # only the 2 real directions
    _, weak = noise_whitener(samples, floor=1e6)
    assert weak.max() < 1e-3  # a high floor leaves the data term as it was
    with pytest.raises(ValueError):
        noise_whitener(samples, floor=0.0)


def test_reweighting_lets_frames_the_noise_model_misses_lean_on_their_neighbours():
    """Frames 25-34 carry noise outside the whitening's samples (a pose the calibration did not
    see): weighted by the inverse variance of their residual they follow their neighbours; the
    frames the model fits keep their weights."""
    rng = np.random.default_rng(2)
    basis, truth, targets, samples = _scene(rng)
    noisy = slice(25, 35)
    targets = targets.copy()
    targets[noisy] += rng.normal(scale=0.02, size=targets[noisy].shape)  # ~ twice a channel's signal
    once = solve_weights(basis, targets, smoothness=0.05, nuisance=samples)
    twice = solve_weights(basis, targets, smoothness=0.05, nuisance=samples, reweight=True)
    err_once, err_twice = np.abs(once - truth)[noisy].mean(), np.abs(twice - truth)[noisy].mean()
    assert err_twice < 0.75 * err_once  # 0.058 -> 0.032
    clean = np.r_[0:20, 40:60]  # away from the noisy frames, as before
    assert np.abs(twice - once)[clean].max() < 0.03


def test_frames_weighted_zero_take_their_weights_from_their_neighbours():
    rng = np.random.default_rng(3)
    basis, truth, _, _ = _scene(rng, f=40)
    clean = np.einsum("fk,kmi->fmi", truth, basis) + rng.normal(scale=5e-4, size=(40,) + basis.shape[1:])
    broken = clean.copy()
    broken[18:21] = rng.normal(scale=0.02, size=broken[18:21].shape)  # flowed frames: not this face's shape
    weights = np.ones(40)
    weights[18:21] = 0.0
    trusted = solve_weights(basis, broken, smoothness=0.5, frame_weights=weights)
    naive = solve_weights(basis, broken, smoothness=0.5)
    err = lambda w: np.abs(w[18:21] - truth[18:21]).mean()  # noqa: E731
    assert err(trusted) < 0.1 < err(naive)
    # the frames far from them are solved as before
    np.testing.assert_allclose(trusted[:10], solve_weights(basis, clean, smoothness=0.5)[:10], atol=0.02)
