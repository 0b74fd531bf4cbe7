"""Where the test data lives: ``$LIFELIKE_TEST_DATA``, else ``../shared/data`` beside the checkout.

The data (CC0 portraits, the LPS scan, a talking-face video, ICT-FaceKit) is never copied into the
repository. Without it the tests that read it are skipped, all under one summary line (see
``tests/conftest.py``); under ``CI=true`` they fail instead, since CI must run them. The same holds for
the assets a source checkout builds (the anny template data, ``make assets``): :func:`missing`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NoReturn

import pytest

from lifelike.testing.data import shared_data

REPO = Path(__file__).resolve().parents[1]
DATA = shared_data(REPO)
SHARED_DATA, PHOTOS, ICT_NPZ, CANONICAL_NPZ, VIDEO = DATA.root, DATA.photos, DATA.ict_npz, DATA.canonical_npz, DATA.video

#: The one reason every skip for missing data gives, so that pytest folds them into one line.
MISSING = (f"needs the shared test data (photos, ICT-FaceKit, video) at {SHARED_DATA}: "
           "set LIFELIKE_TEST_DATA=/path/to/data to point at it")


def missing(reason: str, *, under_ci: str | None = None) -> NoReturn:
    """Skip the test for data or a built asset that is absent; under ``CI=true`` fail instead.

    Parameters
    ----------
    reason : str
        Why the test cannot run (the skip's reason).
    under_ci : str, optional
        The failure's message under CI, when it should say more than ``reason``.
    """
    if os.environ.get("CI") == "true":
        pytest.fail(under_ci or f"{reason} (CI=true: CI must have it, so the test may not be skipped)",
                    pytrace=False)
    pytest.skip(reason)


def shared(path: Path) -> Path:
    """Return ``path``, or skip the test when the shared data is absent (a failure under CI=true)."""
    if not path.exists():
        missing(MISSING, under_ci=f"{path} is missing: CI must have the shared test data "
                "(../shared/data beside the checkout, or LIFELIKE_TEST_DATA)")
    return path
