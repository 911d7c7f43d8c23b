"""Resampling and normalisation of TrajGAN training data, against numpy references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.priors.format import pad_batch, priors_from_arrays
from cia_jax.trajgan.data import fit_normalizer, resample_traj, trajectories_from_priors
from tests.trajgan.trajgan_fixture import reach_close_lift, resample_np


def _priors(traj: np.ndarray):
    t = traj.shape[0]
    return priors_from_arrays(
        {
            "wrist_pos": traj[:, :3],
            "wrist_rot": traj[:, 3:6],
            "keypoints_2d": np.full((t, 1, 2), 0.5),
            "contact": traj[:, 6],
            "object_box": np.tile([0.1, 0.1, 0.2, 0.2], (t, 1)),
        }
    )


def test_resample_matches_numpy_interp_on_padded_batch(compile_counter):
    videos, _ = reach_close_lift(5, seed=3, lengths=(40, 90))
    batch = pad_batch([_priors(v) for v in videos])
    f = jax.jit(jax.vmap(lambda p: resample_traj(p, 64)))
    out = np.asarray(f(batch))
    ref = np.stack([resample_np(v, 64) for v in videos])
    assert out.shape == (5, 64, 7)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, ref, atol=1e-5)  # float32 sample times
    # ends are the first and last valid frames, not padding
    np.testing.assert_allclose(
        out[:, -1], np.stack([v[-1] for v in videos]), atol=1e-5
    )  # float32 sample times
    videos2, _ = reach_close_lift(5, seed=4, lengths=(40, 90))
    batch2 = pad_batch([_priors(v) for v in videos2], length=batch.length)
    with compile_counter as cc:
        jax.block_until_ready(f(batch2))
    assert cc.count == 0


def test_trajectories_from_priors_and_normalizer():
    videos, _ = reach_close_lift(6, seed=5)
    data = np.asarray(trajectories_from_priors([_priors(v) for v in videos], 32))
    ref = np.stack([resample_np(v, 32) for v in videos])
    np.testing.assert_allclose(data, ref, atol=1e-5)  # float32 sample times
    norm = fit_normalizer(jnp.asarray(data))
    flat = ref.reshape(-1, 7).astype(np.float64)
    np.testing.assert_allclose(norm.mean[:6], flat[:, :6].mean(0), atol=1e-5)
    np.testing.assert_allclose(norm.std[:6], flat[:, :6].std(0), rtol=1e-4)
    assert float(norm.mean[6]) == 0.0 and float(norm.std[6]) == 1.0  # gripper left in [0, 1]
    x = jnp.asarray(data)
    np.testing.assert_allclose(norm.denormalize(norm.normalize(x)), x, atol=1e-6)
