from pathlib import Path

import pytest

from shared_data import VIDEO, shared


@pytest.fixture(scope="session")
def shared_video() -> Path:
    return shared(VIDEO)
