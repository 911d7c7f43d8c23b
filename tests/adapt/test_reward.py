"""The adapt stage's alignment reward, both directions, against a numpy reference."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from cia_jax.adapt.host import AdaptConfig
from cia_jax.adapt.reward import alignment_fitness, embed_batch
from cia_jax.align.model import IAAConfig, init_params
from tests.baselines.test_rewards import _videos


def _np_dist(a, b):
    """Per-frame mean of squared distances of unit vectors to their cosine nearest neighbours."""
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    nn = np.argmax(a @ b.T, axis=1)
    return float(np.mean(np.sum((a - b[nn]) ** 2, axis=1)))


def test_fitness_distances_match_numpy_and_one_sided_is_the_paper():
    cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1, out_dim=8)
    params = init_params(cfg, jax.random.PRNGKey(0))
    human, robot = (
        _videos(3, 14, jax.random.PRNGKey(1), 12),
        _videos(2, 10, jax.random.PRNGKey(2), 9),
    )
    z_h = embed_batch(params, human, cfg)
    key = jax.random.PRNGKey(3)
    fit = lambda d: np.asarray(alignment_fitness(params, robot, z_h, human.mask, key, cfg, 2, d))
    one, outcome = fit("one_sided"), fit("outcome")
    two = np.asarray(alignment_fitness(params, robot, z_h, human.mask, key, cfg, 2))  # the default
    with pytest.raises(ValueError, match="distance 'both'; valid: two_sided, one_sided, outcome"):
        fit("both")
    idx = np.asarray(jax.random.choice(key, 3, (2,), replace=False))
    z_r = np.asarray(embed_batch(params, robot, cfg), np.float64)
    zh = np.asarray(z_h, np.float64)
    for b in range(2):
        r = z_r[b, :9]
        ref_one = -np.mean([_np_dist(r, zh[h, :12]) for h in idx])
        ref_two = -np.mean([0.5 * (_np_dist(r, zh[h, :12]) + _np_dist(zh[h, :12], r)) for h in idx])
        assert one[b] == pytest.approx(ref_one, rel=1e-4, abs=1e-6)
        assert two[b] == pytest.approx(ref_two, rel=1e-4, abs=1e-6)
        # outcome: the last quarters (9 -> frames 6..8, 12 -> 9..11) against the whole videos
        ref_out = -np.mean(
            [0.5 * (_np_dist(r[6:], zh[h, :12]) + _np_dist(zh[h, 9:12], r)) for h in idx]
        )
        assert outcome[b] == pytest.approx(ref_out, rel=1e-4, abs=1e-6)
    assert np.all(np.isfinite(two)) and np.all((two >= -4) & (two <= 0))


def test_adapt_config_reward_choice():
    assert AdaptConfig().reward == "outcome"
    with pytest.raises(ValueError, match="one_sided"):
        AdaptConfig(reward="symmetric")


def test_embed_batch_in_chunks_equals_each_videos_embedding(monkeypatch):
    """Batches larger than a chunk run through `lax.map` in chunks of `EMBED_CHUNK_FRAMES // T`
    videos, the last chunk partial: every video's embedding is its own `embed`'s."""
    from cia_jax.adapt import reward
    from cia_jax.align.model import embed

    monkeypatch.setattr(reward, "EMBED_CHUNK_FRAMES", 40)  # 4 videos of 10 frames a chunk
    cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1, out_dim=8)
    params = init_params(cfg, jax.random.PRNGKey(0))
    videos = _videos(10, 10, jax.random.PRNGKey(4), 7)  # chunks of 4, 4 and 2
    reward.embed_batch.clear_cache()
    got = np.asarray(reward.embed_batch(params, videos, cfg))
    reward.embed_batch.clear_cache()
    for b in range(10):
        one = jax.tree.map(lambda x, b=b: x[b], videos)
        np.testing.assert_allclose(got[b], np.asarray(embed(params, one, cfg)), atol=2e-6)


def test_resampled_reward_embeds_the_robot_on_the_human_clock():
    """`resample=(robot_hz, human_hz)`: the robot's 9 real rows at 12.5 Hz are the 20 frames of
    the same 0.64 s at 30 fps, each linearly interpolated (numpy reference), embedded and
    scored as a video of those frames; `AlignmentReward` passes it through."""
    from cia_jax.adapt.reward import AlignmentReward
    from cia_jax.priors.format import Priors

    cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1, out_dim=8)
    params = init_params(cfg, jax.random.PRNGKey(0))
    human = _videos(3, 30, jax.random.PRNGKey(1), 28)
    robot = _videos(2, 10, jax.random.PRNGKey(2), 9)
    z_h = embed_batch(params, human, cfg)
    key = jax.random.PRNGKey(3)
    got = np.asarray(
        alignment_fitness(params, robot, z_h, human.mask, key, cfg, 2, "outcome", (12.5, 30.0))
    )
    t_new = np.arange(20) / 30.0  # (9 - 1) / 12.5 = 0.64 s -> floor(0.64 * 30) + 1 frames
    t_old = np.arange(9) / 12.5
    fields = ("wrist_pos", "wrist_rot", "keypoints_2d", "contact", "object_box")

    def interp(x):  # [9, ...] -> [20, ...], column by column
        flat = np.asarray(x, np.float64).reshape(9, -1)
        cols = [np.interp(t_new, t_old, flat[:, c]) for c in range(flat.shape[1])]
        return np.stack(cols, 1).reshape((20,) + x.shape[1:]).astype(np.float32)

    ref = Priors(
        **{
            f: np.stack([interp(np.asarray(getattr(robot, f))[b, :9]) for b in range(2)])
            for f in fields
        },
        mask=np.ones((2, 20), bool),
    )
    want = np.asarray(alignment_fitness(params, ref, z_h, human.mask, key, cfg, 2, "outcome"))
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    plain = np.asarray(alignment_fitness(params, robot, z_h, human.mask, key, cfg, 2, "outcome"))
    assert not np.allclose(got, plain, atol=1e-4)  # the clock changes the score
    bound = AlignmentReward(params, z_h, human.mask, cfg, 2, "outcome", (12.5, 30.0))
    np.testing.assert_allclose(np.asarray(bound(robot, key)), got, rtol=1e-6)
