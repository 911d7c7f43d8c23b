"""Alignment metrics against scipy / scikit-learn and hand-computed values."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import kendalltau

from cia_jax.align import metrics


def _nn_cos(z_i, z_j):
    a = z_i / np.linalg.norm(z_i, axis=1, keepdims=True)
    b = z_j / np.linalg.norm(z_j, axis=1, keepdims=True)
    return np.argmax(a @ b.T, axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("stride", [1, 2])
def test_kendalls_tau_matches_scipy(seed, stride):
    rng = np.random.default_rng(seed)
    # A noisy monotone path gives ties (several queries on one candidate) and discordances.
    m, n, d = 23, 11, 3
    base = np.linspace(0, 2.5, n)
    z_j = np.stack([np.cos(base), np.sin(base), np.ones(n)], 1) + 0.05 * rng.normal(size=(n, d))
    t = np.sort(rng.uniform(0, 2.5, m)) + 0.3 * rng.normal(size=m)
    z_i = np.stack([np.cos(t), np.sin(t), np.ones(m)], 1)
    nn = _nn_cos(z_i[::stride], z_j[::stride])
    want = kendalltau(np.arange(len(nn)), nn).statistic  # tau-b
    got = float(metrics.kendalls_tau(jnp.asarray(z_i), jnp.asarray(z_j), stride))
    assert len(np.unique(nn)) < len(nn)  # the case has ties
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_kendalls_tau_masked_equals_truncated_and_extremes():
    rng = np.random.default_rng(5)
    z_i, z_j = rng.normal(size=(15, 4)), rng.normal(size=(12, 4))
    mi, mj = np.arange(15) < 10, np.arange(12) < 8
    got = float(metrics.kendalls_tau(jnp.asarray(z_i), jnp.asarray(z_j), 1, mi, mj))
    want = kendalltau(np.arange(10), _nn_cos(z_i[:10], z_j[:8])).statistic
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    z = rng.normal(size=(9, 4))
    assert float(metrics.kendalls_tau(jnp.asarray(z), jnp.asarray(z))) == pytest.approx(1.0)
    assert float(metrics.kendalls_tau(jnp.asarray(z), jnp.asarray(z[::-1]))) == pytest.approx(-1.0)
    # Every frame matched to one frame: undefined, NaN like scipy.
    assert np.isnan(float(metrics.kendalls_tau(jnp.asarray(z), jnp.ones((5, 4)))))


def test_mean_kendalls_tau_over_ordered_pairs():
    rng = np.random.default_rng(6)
    embs = [rng.normal(size=(k, 3)) for k in (8, 11, 9)]
    want = np.mean(
        [
            kendalltau(np.arange(len(a)), _nn_cos(a, b)).statistic
            for i, a in enumerate(embs)
            for j, b in enumerate(embs)
            if i != j
        ]
    )
    np.testing.assert_allclose(metrics.mean_kendalls_tau(embs), want, rtol=1e-5, atol=1e-6)


def test_progression_targets_hand_computed():
    phases = np.array([0, 0, 0, 1, 1, 2, 2, 2])  # last frame of phase 0 is 2, of phase 1 is 4
    got = metrics.progression_targets(phases, 3)
    np.testing.assert_allclose(got[:, 0], (np.arange(8) - 2) / 8)
    np.testing.assert_allclose(got[:, 1], (np.arange(8) - 4) / 8)
    with pytest.raises(ValueError, match="phase 1 missing"):
        metrics.progression_targets(np.array([0, 0, 2]), 3)


def _videos(rng, n, informative):
    embs, phases = [], []
    for _ in range(n):
        length = int(rng.integers(30, 50))
        bounds = np.sort(rng.choice(np.arange(5, length - 5), 2, replace=False))
        ph = np.searchsorted(bounds, np.arange(length), side="right")
        targets = metrics.progression_targets(ph, 3)
        if informative:  # embeddings linear in the targets plus phase one-hot: probes must be exact
            e = np.concatenate([targets, np.eye(3)[ph], rng.normal(size=(length, 2)) * 0.01], 1)
        else:
            e = rng.normal(size=(length, 7))
        embs.append(e)
        phases.append(ph)
    return embs, phases


def test_phase_probes_informative_vs_random():
    rng = np.random.default_rng(7)
    tr, tr_ph = _videos(rng, 10, True)
    va, va_ph = _videos(rng, 4, True)
    cls = metrics.phase_classification(tr, tr_ph, va, va_ph)
    assert set(cls) == {0.1, 0.5, 1.0}
    assert cls[1.0] > 0.97
    assert metrics.phase_progression(tr, tr_ph, va, va_ph) > 0.99
    tr, tr_ph = _videos(rng, 10, False)
    va, va_ph = _videos(rng, 4, False)
    assert metrics.phase_progression(tr, tr_ph, va, va_ph) < 0.2
    out = metrics.evaluate(tr, tr_ph, va, va_ph)
    assert set(out) >= {"phase_class", "phase_progression", "kendalls_tau"}
    assert abs(out["kendalls_tau"]) < 0.3
