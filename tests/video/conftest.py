import pytest
from shared_data import ICT_NPZ, VIDEO, shared


@pytest.fixture(scope="session")
def shared_video():
    return shared(VIDEO)


@pytest.fixture(scope="session")
def ict_model():
    from lifelike.synthetic import load_ict

    return load_ict(shared(ICT_NPZ))
