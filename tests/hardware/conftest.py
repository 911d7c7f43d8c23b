"""Fixtures of the hardware tests."""

import pytest

from tests.hardware.hw_fixtures import safe_traj


@pytest.fixture
def traj():
    return safe_traj()
