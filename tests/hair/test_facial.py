"""Facial hair by region: a clean-shaven face whose long scalp hair falls over the jaw gets no
lower-face hair, nor does a face looking down whose "chin" is the neck's shading and scalp hair
running along the jaw; a full dark beard on dark skin is found on the chin, the lip and both
cheeks."""

from __future__ import annotations

import numpy as np
import pytest

from lifelike.face.landmarks import detect_landmarks
from lifelike.face.regions import face_masks
from lifelike.hair.pipeline import HairOptions, detect_hairs
from lifelike.hair.zones import BEARD, MOUSTACHE
from lifelike.io.images import load_photo
from tests.shared_data import PHOTOS, shared


def _detect(name, **kw):
    photo = load_photo(shared(PHOTOS / f"{name}.jpg"))
    lm = detect_landmarks(photo)
    return detect_hairs(photo.pixels, lm, face_masks(lm, (photo.height, photo.width)), options=HairOptions(**kw))


@pytest.mark.parametrize("name", ["001", "007", "019"])
def test_scalp_hair_over_the_jaw_is_not_a_beard(name):
    det = _detect(name)
    assert not det.facial_hair.present and det.facial_hair.kind == "none"
    assert not np.isin(det.zones.label, (BEARD, MOUSTACHE)).any()
    assert not np.isin(det.region, (BEARD, MOUSTACHE)).any()
    # Without the region decision the same photo has beard traces (the scalp hair's).
    assert np.isin(_detect(name, facial_regions=False).region, (BEARD, MOUSTACHE)).sum() > 10


def test_dense_dark_beard_found_in_every_region():
    fh = _detect("071").facial_hair
    assert fh.present and fh.kind == "beard"
    assert all(fh.regions[k].hair for k in ("moustache", "right_cheek", "left_cheek"))
    summary = fh.summary()
    assert set(summary) == {"present", "kind", "coverage", "strands"}


def test_ridges_along_the_jaw_are_counted_against_it():
    from lifelike.face.landmarks import IBUG68
    from lifelike.hair.facial import _along_jaw
    from lifelike.types import Landmarks

    pts = np.zeros((478, 3))
    pts[IBUG68[:17], 0] = np.linspace(10, 90, 17)
    pts[IBUG68[:17], 1] = 50.0                      # a straight horizontal jaw at row 50
    lm = Landmarks(points=pts, box=np.array([0, 0, 100, 100.0]), confidence=1.0, face_index=0, n_faces=1)
    ridges = np.zeros((100, 100), bool)
    ridges[55, 20:80] = True
    along = np.zeros((100, 100))                    # O = 0: along image x, i.e. along this jaw
    assert _along_jaw(lm, along, ridges, (0, 0), 20.0) == 1.0
    assert _along_jaw(lm, along + np.pi / 2, ridges, (0, 0), 20.0) == 0.0
    assert _along_jaw(lm, along + np.deg2rad(170), ridges, (0, 0), 20.0) == 1.0   # O is modulo pi
