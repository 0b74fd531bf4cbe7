"""Shared fixtures: paths to ../shared/data (never copied into the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared_data import ICT_NPZ, PHOTOS, shared  # noqa: F401  (tests/ is on pythonpath)


@pytest.fixture(scope="session")
def photo_paths() -> dict[str, Path]:
    return {name: shared(PHOTOS / f"{name}.jpg") for name in ("028", "071", "050", "016")}


@pytest.fixture(scope="session")
def ict_model():
    from lifelike.synthetic import load_ict

    return load_ict(shared(ICT_NPZ))
