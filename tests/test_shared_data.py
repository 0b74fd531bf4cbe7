"""The one helper for absent test data: a skip on a workstation, a failure under CI."""

from __future__ import annotations

import pytest

from shared_data import MISSING, missing, shared


def test_absent_data_skips_the_test_with_the_one_folded_reason(monkeypatch, tmp_path):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="needs the shared test data"):
        shared(tmp_path / "absent.npz")
    with pytest.raises(pytest.skip.Exception) as skipped:
        missing("the anny data is not built")
    assert str(skipped.value) == "the anny data is not built"
    assert MISSING.startswith("needs the shared test data")


def test_absent_data_fails_under_ci(monkeypatch, tmp_path):
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="absent.npz is missing: CI must have"):
        shared(tmp_path / "absent.npz")
    with pytest.raises(pytest.fail.Exception, match="the anny data is not built .CI=true"):
        missing("the anny data is not built")


def test_present_data_is_returned_as_is(monkeypatch, tmp_path):
    monkeypatch.setenv("CI", "true")
    path = tmp_path / "here.npz"
    path.write_bytes(b"")
    assert shared(path) == path
