"""The whole-head template, built once for the head tests."""

from __future__ import annotations

import pytest

from lifelike.errors import MissingDependencyError
from lifelike.head.template import head_template
from shared_data import missing


@pytest.fixture(scope="session")
def template():
    try:
        return head_template()
    except MissingDependencyError as exc:
        missing(f"the head template needs the anny wheel's data files: {exc}")
