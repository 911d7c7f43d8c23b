"""TrajGAN's training curves through the host callback: one record per chunk with the chunk's
losses, MMD on schedule, and a resumed run replaces what came after its checkpoint.

The check runs in a fresh interpreter (`python -m tests.test_curves DIR`): it compiles the
TrajGAN training chunk, and late in a long-lived xdist worker (after hundreds of tests)
jaxlib 0.10.2's XLA:CPU compiler crashed with a segmentation fault inside that compile
(2026-12-20, fresh machine, `make test`; the same test passes alone), which takes the worker
down and fails the run.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import train
from experiments import curves
from tests.trajgan.trajgan_fixture import dataset


def test_trajgan_curves_per_chunk_and_after_resume(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "tests.test_curves", str(tmp_path)],
        check=True,
        cwd=Path(__file__).resolve().parents[1],
        timeout=900,
    )


def check_curves(tmp_path: Path) -> None:
    data = jnp.asarray(dataset(64, 0)[0])
    cfg = dataclasses.replace(TrajGANConfig.quick(num_steps=400), chunk=200, checkpoint_every=1)
    path = tmp_path / "trajgan" / "metrics.jsonl"
    seen = []

    def cb(step, metrics, state):
        seen.append(step)
        rec(step, metrics, state)

    rec = curves.TrajGANCurves(path, cfg, data, jax.random.key(3), mmd_every=2)
    train(cfg, data, jax.random.key(0), workdir=tmp_path / "trajgan", log=False, on_chunk=cb)
    rows = curves.read_jsonl(path)
    assert seen == [200, 400] and [r["step"] for r in rows] == [200, 400]
    assert {"d_loss", "g_loss", "dc_loss", "r1"} <= set(rows[0]["loss"])
    assert "mmd" not in rows[0] and set(rows[1]["mmd"]) == {"mmd_gen", "mmd_base", "ratio"}
    assert all(np.isfinite(v) for r in rows for v in r["loss"].values())
    # A line past the last checkpoint (a killed run that had logged one more chunk) is dropped
    # when training resumes from step 400 and records step 600 again.
    with path.open("a") as f:
        f.write(json.dumps({"step": 600, "loss": {"d_loss": 99.0}}) + "\n")
    cfg2 = dataclasses.replace(cfg, num_steps=600)
    rec2 = curves.TrajGANCurves(path, cfg2, data, jax.random.key(3), mmd_every=2)
    train(cfg2, data, jax.random.key(0), workdir=tmp_path / "trajgan", log=False, on_chunk=rec2)
    rows = curves.read_jsonl(path)
    assert [r["step"] for r in rows] == [200, 400, 600]
    assert rows[2]["loss"]["d_loss"] != 99.0 and "mmd" in rows[2]  # the last step has MMD
    series = curves.read_series(tmp_path)
    assert [s for s, _ in series["trajgan/loss/g_loss"]] == [200, 400, 600]


if __name__ == "__main__":
    check_curves(Path(sys.argv[1]))
