"""Facial hair by region: a clean-shaven face whose long scalp hair falls over the jaw gets no
lower-face hair, nor does a face looking down whose "chin" is the neck's shading and scalp hair
running along the jaw, nor one whose scalp hair lies across the neck below the chin; a full dark
beard on dark skin is found on the chin, the lip and both cheeks, and a short dense one on its
cheeks by the chin's hair colour."""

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


def test_a_chin_whose_ridges_all_lie_below_the_jaw_has_no_hair():
    # 054: a clean-shaven face, scalp hair falling across the neck under the chin.
    fh = _detect("054").facial_hair
    assert fh.regions["chin"].on_face < 0.01 and fh.regions["chin"].texture >= 0.06
    assert not fh.present and not fh.allowed.any()


def test_a_short_dense_beard_is_read_on_the_cheeks_by_its_colour():
    # 006: a short dense beard on dark skin along the jaw; its cheeks have few separable hairs.
    fh = _detect("006").facial_hair
    cheeks = [fh.regions[k] for k in ("right_cheek", "left_cheek")]
    assert fh.kind == "beard" and all(c.hair for c in cheeks)
    assert all(c.texture < 0.035 and c.beard_coloured > 0.5 for c in cheeks), cheeks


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
