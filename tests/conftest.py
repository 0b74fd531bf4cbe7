"""Shared fixtures: the shared test data (``tests/shared_data.py``, never copied into the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared_data import ICT_NPZ, MISSING, PHOTOS, shared  # noqa: F401  (tests/ is on pythonpath)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """Every skip for missing shared data is reported at one place, so ``-ra`` prints ONE line."""
    report = yield
    longrepr = report.longrepr
    if report.skipped and isinstance(longrepr, tuple) and longrepr[2].endswith(MISSING):
        report.longrepr = ("tests/shared_data.py", 1, longrepr[2])
    return report


@pytest.fixture(scope="session")
def photo_paths() -> dict[str, Path]:
    return {name: shared(PHOTOS / f"{name}.jpg") for name in ("028", "071", "050", "016")}


@pytest.fixture(scope="session")
def ict_model():
    from lifelike.testing.faces import load_ict

    return load_ict(shared(ICT_NPZ))


@pytest.fixture(scope="session")
def bearded_photo(tmp_path_factory, photo_paths) -> Path:
    """The bearded, smiling face (071) downscaled to 500 px: a real photo that runs fast."""
    import cv2

    image = cv2.imread(str(photo_paths["071"]))
    path = tmp_path_factory.mktemp("photo") / "bearded man.jpg"  # a space in the name on purpose
    cv2.imwrite(str(path), cv2.resize(image, (500, 500), interpolation=cv2.INTER_AREA))
    return path


@pytest.fixture(scope="session")
def character(bearded_photo):
    """The whole pipeline run once in-process on ``bearded_photo`` (default options)."""
    from lifelike.pipeline import reconstruct

    return reconstruct(bearded_photo)


@pytest.fixture(scope="session")
def character_dir(tmp_path_factory, character) -> Path:
    """``character`` written out as ``lifelike reconstruct`` does."""
    from lifelike.outputs import write_outputs

    out = tmp_path_factory.mktemp("character") / "out"
    write_outputs(character, out)
    return out
