"""Facial hair by region: a clean-shaven face whose long scalp hair falls over the jaw gets no
lower-face hair; a full dark beard on dark skin is found on the chin, the lip and both cheeks."""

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


@pytest.mark.parametrize("name", ["001", "007"])
def test_scalp_hair_over_the_jaw_is_not_a_beard(name):
    det = _detect(name)
    assert not det.facial_hair.present and det.facial_hair.kind == "none"
    assert not np.isin(det.zones.label, (BEARD, MOUSTACHE)).any()
    assert not np.isin(det.region, (BEARD, MOUSTACHE)).any()
    # Without the region decision the same photo has beard traces (the scalp hair's).
    assert np.isin(_detect(name, facial_regions=False).region, (BEARD, MOUSTACHE)).sum() > 20


def test_dense_dark_beard_found_in_every_region():
    fh = _detect("071").facial_hair
    assert fh.present and fh.kind == "beard"
    assert all(fh.regions[k].hair for k in ("moustache", "right_cheek", "left_cheek"))
    summary = fh.summary()
    assert set(summary) == {"present", "kind", "coverage", "strands"}
