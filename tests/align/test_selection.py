"""Alignment distance (the reward) and video selection."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.align import selection


def ref_distance(z_r, z_h):
    """Eq. reward per frame, from the definition: nearest neighbour by cosine, squared L2."""
    a = z_r / np.linalg.norm(z_r, axis=1, keepdims=True)
    b = z_h / np.linalg.norm(z_h, axis=1, keepdims=True)
    total = 0.0
    for t in range(len(a)):
        best = max(range(len(b)), key=lambda s: float(a[t] @ b[s]))
        total += float(np.sum((a[t] - b[best]) ** 2))
    return total / len(a)


def test_distance_against_reference_and_masks():
    rng = np.random.default_rng(0)
    z_r, z_h = rng.normal(size=(9, 5)), rng.normal(size=(13, 5))
    np.testing.assert_allclose(
        selection.alignment_distance(jnp.asarray(z_r), jnp.asarray(z_h)),
        ref_distance(z_r, z_h),
        rtol=1e-5,
    )
    pad_r = np.concatenate([z_r, rng.normal(size=(4, 5))])
    pad_h = np.concatenate([z_h, rng.normal(size=(3, 5))])
    got = selection.alignment_distance(
        jnp.asarray(pad_r), jnp.asarray(pad_h), jnp.arange(13) < 9, jnp.arange(16) < 13
    )
    np.testing.assert_allclose(got, ref_distance(z_r, z_h), rtol=1e-5)
    assert float(selection.alignment_distance(jnp.asarray(z_r), jnp.asarray(z_r))) < 1e-6
    g = jax.grad(lambda a: selection.alignment_distance(a, jnp.asarray(z_h)))(jnp.asarray(z_r))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_select_videos_drops_outliers():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(30, 8))
    # Time-warped noisy copies of one sequence (every frame kept, some repeated) align well.
    warp = lambda k: np.sort(np.concatenate([np.arange(30), rng.choice(30, k)]))
    good = [base[warp(k)] + 0.05 * rng.normal(size=(30 + k, 8)) for k in range(6)]
    bad = [rng.normal(size=(25, 8)) for _ in range(2)]
    keep, dist = selection.select_videos(good + bad, jax.random.key(0), threshold=0.5, n_ref=5)
    assert keep.tolist() == [True] * 6 + [False] * 2
    assert dist.shape == (8,)
    refs = selection.reference_sets(jax.random.key(0), 8, 5)
    assert refs.shape == (8, 5)
    assert all(k not in refs[k] and len(set(refs[k])) == 5 for k in range(8))


def test_two_sided_distance_against_numpy_with_masks():
    rng = np.random.default_rng(1)
    z_r, z_h = rng.normal(size=(9, 5)), rng.normal(size=(13, 5))
    m_r, m_h = np.arange(9) < 7, np.arange(13) < 10  # padding at the ends
    ref = 0.5 * (ref_distance(z_r[:7], z_h[:10]) + ref_distance(z_h[:10], z_r[:7]))
    got = jax.jit(selection.two_sided_distance)(
        jnp.asarray(z_r), jnp.asarray(z_h), jnp.asarray(m_r), jnp.asarray(m_h)
    )
    np.testing.assert_allclose(got, ref, rtol=1e-5)
    # coverage: a robot video holding one human frame is near one-sidedly, far two-sidedly
    hold = np.repeat(z_h[:1], 9, axis=0)
    one = float(selection.alignment_distance(jnp.asarray(hold), jnp.asarray(z_h)))
    two = float(selection.two_sided_distance(jnp.asarray(hold), jnp.asarray(z_h)))
    assert (
        one < 1e-6 and two == pytest.approx(0.5 * ref_distance(z_h, hold), rel=1e-5) and two > 0.1
    )


def test_outcome_distance_matches_the_last_quarters_to_the_whole_other_video():
    rng = np.random.default_rng(2)
    z_r, z_h = rng.normal(size=(12, 5)), rng.normal(size=(20, 5))
    m_r, m_h = np.arange(12) < 11, np.arange(20) < 17  # 11 and 17 real frames
    # numpy reference: the real frames, the tails from floor(0.75 n) on
    r, h = z_r[:11], z_h[:17]
    ref = 0.5 * (ref_distance(r[int(0.75 * 11) :], h) + ref_distance(h[int(0.75 * 17) :], r))
    got = jax.jit(selection.outcome_distance)(
        jnp.asarray(z_r), jnp.asarray(z_h), jnp.asarray(m_r), jnp.asarray(m_h)
    )
    np.testing.assert_allclose(got, ref, rtol=1e-5)
    # padding at the start (a mask that begins later) counts from the first real frame
    m_late = np.arange(12) >= 2  # 10 real frames: 2..11
    want = np.zeros(12, bool)
    want[2 + int(0.75 * 10) :] = True
    np.testing.assert_array_equal(selection.tail_mask(jnp.asarray(m_late), 0.25), want)
    # a one-frame video keeps its frame
    np.testing.assert_array_equal(
        selection.tail_mask(jnp.asarray(np.arange(4) < 1), 0.25), [True, False, False, False]
    )
    # an execution that never reaches the demonstration's end is far by this distance, while
    # the two-sided one is diluted by the phases it shares: the first half of the demo, held
    half = np.concatenate([z_h[:8], np.repeat(z_h[7:8], 9, axis=0)])
    two = float(selection.two_sided_distance(jnp.asarray(half), jnp.asarray(z_h[:17])))
    out = float(selection.outcome_distance(jnp.asarray(half), jnp.asarray(z_h[:17])))
    assert out > 1.5 * two
