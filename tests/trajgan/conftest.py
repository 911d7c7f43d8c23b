"""Shared fixtures for the TrajGAN tests: a fixture data set and one generator trained on it."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from cia_jax.trajgan.model import TrajGANConfig  # noqa: E402
from cia_jax.trajgan.train import train  # noqa: E402
from tests.trajgan.trajgan_fixture import dataset  # noqa: E402


@pytest.fixture(scope="session")
def fixture_data():
    """`(train [512, 64, 7], held_out [256, 64, 7])` reach-close-lift trajectories (float32)."""
    tr, _ = dataset(512, 0)
    held, _ = dataset(256, 1)
    return tr, held


@pytest.fixture(scope="session")
def trained(fixture_data):
    """TrajGAN params trained with the quick config on the fixture family (~1 min of CPU)."""
    tr, _ = fixture_data
    return train(TrajGANConfig.quick(), jnp.asarray(tr), jax.random.key(0), log=False)


class CompileCounter:
    """Counts XLA compilations while active (jax.monitoring duration events)."""

    def __init__(self):
        self.count = 0

    def __enter__(self):
        self.count = 0
        self._active = True
        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def _listen(self, event, duration, **kwargs):
        if self._active and event == "/jax/core/compile/backend_compile_duration":
            self.count += 1

    def __exit__(self, *exc):
        self._active = False


@pytest.fixture
def compile_counter():
    return CompileCounter()


def np_rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)
