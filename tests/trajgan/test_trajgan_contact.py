"""Contact point C(tau) against a float64 numpy transcription of its definition."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.trajgan.contact import LEVEL, TEMPERATURE, contact_point


def contact_np(tau: np.ndarray) -> np.ndarray:
    tau = tau.astype(np.float64)
    s = 1.0 / (1.0 + np.exp(-(tau[:, 6] - LEVEL) / TEMPERATURE))
    w = np.maximum(np.diff(s), 0.0)
    mid = 0.5 * (tau[1:, :3] + tau[:-1, :3])
    return (w @ mid + 1e-6 * tau[:, :3].mean(0)) / (w.sum() + 1e-6)


def _traj(rng, steps=64, close_at=30):
    pos = np.cumsum(rng.normal(0, 0.01, (steps, 3)), axis=0)
    rot = rng.normal(0, 0.1, (steps, 3))
    grip = (np.arange(steps) > close_at).astype(float)
    return np.concatenate([pos, rot, grip[:, None]], axis=1).astype(np.float32)


def test_step_close_gives_crossing_midpoint_and_matches_numpy():
    rng = np.random.default_rng(0)
    tau = _traj(rng, close_at=30)
    c = np.asarray(jax.jit(contact_point)(jnp.asarray(tau)))
    np.testing.assert_allclose(c, 0.5 * (tau[30, :3] + tau[31, :3]), atol=1e-4)
    np.testing.assert_allclose(c, contact_np(tau), atol=1e-5)


def test_smooth_close_bumps_and_batch_match_numpy():
    rng = np.random.default_rng(1)
    taus = []
    for i in range(8):
        tau = _traj(rng, close_at=20 + 3 * i)
        t = np.arange(64)
        tau[:, 6] = 1.0 / (1.0 + np.exp(-(t - (20 + 3 * i)) / rng.uniform(0.5, 3.0)))
        tau[3:6, 6] += np.array([0.1, 0.25, 0.1])  # a smoothed detector flip, below the level
        taus.append(tau)
    taus = np.stack(taus)
    c = np.asarray(jax.vmap(contact_point)(jnp.asarray(taus)))
    ref = np.stack([contact_np(t) for t in taus])
    np.testing.assert_allclose(c, ref, atol=1e-5)
    # the sub-threshold bump moves C by less than 1% of its distance to the bump
    no_bump = taus.copy()
    no_bump[:, 3:6, 6] -= np.array([0.1, 0.25, 0.1])
    c0 = np.asarray(jax.vmap(contact_point)(jnp.asarray(no_bump)))
    dist = np.linalg.norm(taus[:, 4, :3] - c0, axis=1)
    assert np.all(np.linalg.norm(c - c0, axis=1) < 0.01 * dist)


def test_never_closing_is_mean_position_and_gradient_finite():
    rng = np.random.default_rng(2)
    tau = _traj(rng, close_at=100)  # gripper stays open
    c = np.asarray(contact_point(jnp.asarray(tau)))
    np.testing.assert_allclose(c, tau[:, :3].mean(0), atol=1e-5)
    tau2 = jnp.asarray(_traj(rng))
    g = jax.grad(lambda t: jnp.sum(contact_point(t)))(tau2)
    assert np.all(np.isfinite(np.asarray(g)))
    assert float(jnp.abs(g[:, :3]).sum()) > 0.5  # positions receive the gradient
