"""`cia_jax.parallel` on 8 forced CPU devices: sharded TS-CEM, data-parallel training and
sharded checkpoints equal their single-device counterparts.

The device count of the CPU backend is fixed when jax is first imported, which pytest's own
process has already done on one device, so the checks (`checks.py`, see there for each check
and its tolerance) run in one subprocess per group with
`XLA_FLAGS=--xla_force_host_platform_device_count=8` and report back as JSON.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
FAST = [
    *("mesh", "tscem_synthetic", "tscem_plans", "checkpoint", "align_dp", "trajgan_dp"),
    "sim_robot_on_host",
]
SLOW = ["tscem_evaluate", "tscem_mjx", "align_dp_iaa", "align_epoch_dp", "trajgan_chunk_dp"]


def _run(names: list[str], tmp: Path, timeout: int) -> dict:
    out = tmp / "results.json"
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    subprocess.run(
        [sys.executable, str(HERE / "checks.py"), str(out), *names],
        env=env,
        timeout=timeout,
        check=False,
        cwd=HERE.parents[1],
    )
    return json.loads(out.read_text()) if out.exists() else {}


@pytest.fixture(scope="module")
def fast_results(tmp_path_factory):
    return _run(FAST, tmp_path_factory.mktemp("parallel_fast"), timeout=900)


@pytest.fixture(scope="module")
def slow_results(tmp_path_factory):
    return _run(SLOW, tmp_path_factory.mktemp("parallel_slow"), timeout=3600)


def _check(results: dict, name: str) -> None:
    assert name in results, f"check {name} did not report (subprocess crashed or timed out)"
    r = results[name]
    assert r["ok"], f"check {name} failed:\n{r['error']}"


@pytest.mark.parametrize("name", FAST)
def test_parallel(fast_results, name):
    _check(fast_results, name)


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_parallel_slow(slow_results, name):
    _check(slow_results, name)
