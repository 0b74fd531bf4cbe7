"""Gabor orientation analysis, Eqs. (3.1)-(3.4)."""

import cv2
import numpy as np
import pytest

from lifelike.hair.orientation import gabor_kernels, orientation_difference, orientation_maps
from lifelike.testing.hair import draw_strands


@pytest.mark.parametrize("wavelength", [2.0, 3.0, 4.0])
def test_kernels_zero_mean_unit_lobe(wavelength):
    k = gabor_kernels(wavelength, 18)
    assert k.shape[0] == 18
    np.testing.assert_allclose(k.sum(axis=(1, 2)), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.where(k > 0, k, 0).sum(axis=(1, 2)), 1.0)
    # Kernel j and j + 9 are the same filter turned by 90 degrees.
    np.testing.assert_allclose(np.rot90(k[0]), k[9], atol=1e-6)


def _lines(angles, size=200, contrast=0.5):
    # Anti-aliased (supersampled) like a photo; truth is the one-pixel centre line.
    c = np.array([size / 2, size / 2])
    polys = [np.stack([c - 60 * np.array([np.cos(a), np.sin(a)]), c + 60 * np.array([np.cos(a), np.sin(a)])])
             for a in angles]
    img, cover, _ = draw_strands(np.full((size, size, 3), 0.75, np.float32), polys, [1.2] * len(polys),
                                 (0.75 - contrast,) * 3)
    truth = np.zeros((size, size), np.uint8)
    for p in polys:
        cv2.line(truth, tuple(np.round(p[0]).astype(int)), tuple(np.round(p[1]).astype(int)), 1, 1)
    return img, truth.astype(bool)


@pytest.mark.parametrize("angle_deg", [0, 23, 45, 90, 127, 170])
def test_orientation_of_a_planted_line(angle_deg):
    img, truth = _lines([np.deg2rad(angle_deg)])
    maps = orientation_maps(img, np.ones(truth.shape, bool), face_px=500)
    grow = lambda m: cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)  # noqa: E731
    # Recall: the line's pixels are within one pixel of H (the ridge of a staircase line falls
    # between its pixels) ...
    assert (truth & grow(maps.hair)).sum() > 0.9 * truth.sum()
    # ... and H hugs the line: (almost) no hair pixel more than one pixel away.
    assert (maps.hair & ~grow(truth)).sum() <= 0.05 * maps.hair.sum()
    err = np.rad2deg(orientation_difference(maps.orientation[maps.hair], np.deg2rad(angle_deg)))
    assert np.median(err) < 3.0


def test_blank_skin_has_no_hair():
    rng = np.random.default_rng(0)
    img = np.clip(0.7 + rng.normal(0, 0.01, (160, 160, 3)), 0, 1).astype(np.float32)
    region = np.zeros((160, 160), bool)
    region[20:140, 20:140] = True
    ref = np.zeros_like(region)
    ref[:, :15] = True
    maps = orientation_maps(img, region, face_px=400, reference=ref)
    assert maps.hair.sum() < 0.002 * region.sum()


def test_large_face_is_analysed_at_reference_scale():
    # The same line pattern magnified 3x (a face 3x larger) gives the same hairs at working scale.
    img, truth = _lines([0.4, 1.9], size=150)
    small = orientation_maps(img, np.ones(truth.shape, bool), face_px=600)
    big_img = cv2.resize(img, (450, 450), interpolation=cv2.INTER_CUBIC)
    big = orientation_maps(big_img, np.ones((450, 450), bool), face_px=1800, reference_face_px=600)
    assert big.scale == pytest.approx(3.0)
    assert abs(big.response.shape[0] - small.response.shape[0]) <= 2
    both = small.hair[: big.hair.shape[0], : big.hair.shape[1]]
    inter = (both & big.hair[: both.shape[0], : both.shape[1]]).sum()
    assert inter > 0.6 * small.hair.sum()


def test_coordinates_round_trip():
    img, truth = _lines([0.0])
    maps = orientation_maps(img, truth | np.roll(truth, 30, axis=0), face_px=2000, reference_face_px=1000)
    xy = np.array([[10.0, 20.0], [100.5, 3.25]])
    np.testing.assert_allclose(maps.to_photo(maps.to_work(xy)), xy)
