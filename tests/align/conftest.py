"""Fixtures of the alignment tests."""

from __future__ import annotations

import numpy as np
import pytest

from tests.align.align_fixtures import make_video


@pytest.fixture
def videos():
    rng = np.random.default_rng(0)
    return [make_video(rng, int(n)) for n in rng.integers(40, 56, size=6)]
