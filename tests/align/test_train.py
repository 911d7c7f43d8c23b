"""Trainer: frame sampling, one jitted step per loss family, kill-and-resume from checkpoints."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.align import train
from cia_jax.align.model import IAAConfig
from cia_jax.priors.format import pad_batch

ROOT = Path(__file__).resolve().parents[2]
TINY = dict(
    model=IAAConfig(window=5, dim=16, heads=2, temporal_layers=1),
    frames=8,
    pairs=2,
    epochs=4,
    steps_per_epoch=3,
    warmup=2,
    keep=2,
)


def test_sample_frames_sorted_distinct_real():
    mask = jnp.arange(30) < 21
    f, v = train.sample_frames(jax.random.key(0), mask, 10)
    f = np.asarray(f)
    assert bool(v.all()) and np.all(np.diff(f) > 0) and f.max() < 21
    f, v = train.sample_frames(jax.random.key(1), jnp.arange(30) < 6, 10)  # fewer real than k
    assert int(v.sum()) == 6 and sorted(np.asarray(f)[np.asarray(v)]) == list(np.asarray(f)[:6])


@pytest.mark.parametrize("method", ["iaa", "lav"])
def test_train_step_runs_and_learns(videos, method):
    cfg = train.get_config(**TINY, method=method)
    state = train.init_state(cfg, jax.random.key(0))
    data = pad_batch(videos)
    step = jax.jit(train.train_step, static_argnames="cfg")
    key = jax.random.key(1)
    state1, m = step(state, data, key, cfg=cfg)
    assert np.isfinite(float(m["loss"])) and int(state1.step) == 1
    state1, m2 = step(state1, data, key, cfg=cfg)
    # The first call sees freshly initialised (uncommitted) arrays, later ones step outputs;
    # from the second call on nothing may compile.
    compiled = step._cache_size()
    for _ in range(18):
        state1, m2 = step(state1, data, key, cfg=cfg)  # same batch: the loss must drop
    assert float(m2["loss"]) < float(m["loss"])
    assert step._cache_size() == compiled <= 2


@pytest.mark.slow
@pytest.mark.parametrize(
    "method", ["tcc", "casa", "iaa_pose", "iaa_no_ha", "iaa_no_ml", "iaa_no_attn"]
)
def test_train_step_other_methods(videos, method):
    cfg = train.get_config(**TINY, method=method)
    state = train.init_state(cfg, jax.random.key(0))
    _, m = jax.jit(train.train_step, static_argnames="cfg")(
        state, pad_batch(videos), jax.random.key(1), cfg=cfg
    )
    assert np.isfinite(float(m["loss"]))


SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    from cia_jax.align import train
    from cia_jax.align.model import IAAConfig
    from tests.align.align_fixtures import make_video

    rng = np.random.default_rng(0)
    videos = [make_video(rng, int(n)) for n in rng.integers(40, 56, size=6)]
    cfg = train.get_config(model=IAAConfig(window=5, dim=16, heads=2, temporal_layers=1), frames=8,
                           pairs=2, epochs=4, steps_per_epoch=3, warmup=2, keep=2)
    if sys.argv[2] == "kill":  # SIGKILL ourselves in the middle of epoch 3
        real = train.make_epoch_fn
        calls = []
        def patched(c):
            fn = real(c)
            def run(*a):
                calls.append(1)
                if len(calls) == 3:
                    os.kill(os.getpid(), signal.SIGKILL)
                return fn(*a)
            return run
        train.make_epoch_fn = patched
    state = train.train(cfg, sys.argv[1], videos)
    np.save(os.path.join(sys.argv[1], "final.npy"), np.concatenate(
        [np.ravel(x) for x in __import__("jax").tree.leaves(state.params)]))
    """
)


def test_killed_run_resumes_from_last_checkpoint(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def run(workdir, mode):
        return subprocess.run(
            [sys.executable, script, workdir, mode],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
        )

    def epochs(workdir):
        return [
            json.loads(x)["epoch"] for x in (workdir / "metrics.jsonl").read_text().splitlines()
        ]

    killed = tmp_path / "killed"
    r = run(killed, "kill")
    assert r.returncode == -9, r.stderr[-2000:]
    assert epochs(killed) == [1, 2]
    assert sorted(p.name for p in (killed / "ckpt").iterdir() if p.name.isdigit()) == ["1", "2"]
    r = run(killed, "resume")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resumed from checkpoint epoch 2" in r.stderr
    assert epochs(killed) == [1, 2, 3, 4]
    # keep=2: only the last two checkpoints remain.
    assert sorted(p.name for p in (killed / "ckpt").iterdir() if p.name.isdigit()) == ["3", "4"]
    # The resumed run ends where an uninterrupted run (same config and seed) ends. That run is
    # a third process, so it reads the first one's compiles from the persistent test cache
    # (in this process it compiled everything again: 30-40 s of a fresh-clone suite).
    fresh = tmp_path / "fresh"
    r = run(fresh, "fresh")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resumed" not in r.stderr
    assert epochs(fresh) == [1, 2, 3, 4]
    np.testing.assert_allclose(
        np.load(killed / "final.npy"), np.load(fresh / "final.npy"), rtol=1e-5, atol=1e-6
    )
