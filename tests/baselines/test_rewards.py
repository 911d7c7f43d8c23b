"""The alignment reward sources: the per-frame rewards are the summands of Eq. reward (numpy
reference), and their mean is exactly the adapt stage's `alignment_fitness`."""

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.adapt.reward import alignment_fitness, embed_batch
from cia_jax.align.model import IAAConfig, init_params
from cia_jax.baselines import rewards
from cia_jax.priors.format import Priors


def _videos(n, t, key, valid):
    k = jax.random.split(key, 4)
    return Priors(
        wrist_pos=jnp.cumsum(jax.random.normal(k[0], (n, t, 3)) * 0.01, axis=1),
        wrist_rot=jax.random.normal(k[1], (n, t, 3)) * 0.1,
        keypoints_2d=jax.random.uniform(k[2], (n, t, 1, 2)),
        contact=(jnp.arange(t) > t // 2).astype(jnp.float32)[None].repeat(n, 0),
        object_box=jax.random.uniform(k[3], (n, t, 4)),
        mask=jnp.arange(t)[None].repeat(n, 0) < valid,
    )


def test_alignment_source_matches_reward_and_numpy():
    cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1, out_dim=8)
    params = init_params(cfg, jax.random.PRNGKey(0))
    human = _videos(3, 14, jax.random.PRNGKey(1), 12)
    robot = _videos(2, 10, jax.random.PRNGKey(2), 9)
    z_h = embed_batch(params, human, cfg)
    key = jax.random.PRNGKey(3)
    src = rewards.alignment_source("iaa", params, cfg, z_h, human.mask, n_demos=2)
    frames = src.frames(robot, key)
    # the per-frame source is the one-sided (paper's) reward
    ref_fit = np.asarray(
        alignment_fitness(params, robot, z_h, human.mask, key, cfg, 2, distance="one_sided")
    )
    np.testing.assert_allclose(src.fitness(robot, key), ref_fit, rtol=1e-5, atol=1e-6)
    # numpy: nearest neighbour by cosine in each chosen demo, squared distance of unit vectors
    idx = np.asarray(jax.random.choice(key, 3, (2,), replace=False))
    z_r = np.asarray(embed_batch(params, robot, cfg), np.float64)
    unit = lambda z: z / np.linalg.norm(z, axis=-1, keepdims=True)
    for b in range(2):
        want = np.zeros(10)
        for h in idx:
            zh = unit(np.asarray(z_h[h], np.float64))[:12]
            zr = unit(z_r[b])
            nn = np.argmax(zr @ zh.T, axis=1)
            want += -np.sum((zr - zh[nn]) ** 2, axis=1) / 2
        want[9:] = 0.0
        np.testing.assert_allclose(frames[b], want, atol=1e-5)
