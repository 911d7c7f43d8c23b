"""The one candidate evaluation (`cia_jax.adapt.evaluate`) against the chain run per candidate.

The simulator here is a cheap traceable stand-in (the MJX rollout is compared between the host
and the sharded path in `tests/parallel`, check `tscem_evaluate`): it records what it was
given and returns priors made from the commands, with a 2 pi flip of the rotation on odd
frames that the evaluation must unwrap before scoring.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.common import random_priors
from benchmarks.inversion import make_params
from cia_jax.adapt import evaluate as ev
from cia_jax.adapt.feasible import feasible_plan_and_start
from cia_jax.adapt.reward import AlignmentReward, alignment_fitness, embed_batch
from cia_jax.align.model import IAAConfig, init_params
from cia_jax.kinematics.rotations import unwrap_axis_angle
from cia_jax.priors.format import Priors
from cia_jax.sim import scenes
from cia_jax.trajgan.data import Normalizer
from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import generate

TASK, STEPS, DT = "wipe", 8, 0.04  # wipe: an open-hand task, `robot_command` zeroes the hand


def _fake_simulate(record: list):
    def simulate(layouts, commands, starts):
        record.append((layouts, commands, starts))
        n = jnp.arange(commands.shape[1]) % 2
        axis = commands[..., 3:6] / jnp.linalg.norm(commands[..., 3:6], axis=-1, keepdims=True)
        rot = commands[..., 3:6] - (2 * jnp.pi * n)[None, :, None] * axis  # the same rotation
        b, t = commands.shape[:2]
        priors = Priors(
            wrist_pos=commands[..., :3] + layouts.target[:, None, :],
            wrist_rot=rot,
            keypoints_2d=jnp.full((b, t, 1, 2), 0.5) + 0.1 * commands[..., None, :2],
            contact=jax.nn.sigmoid(commands[..., 2]),
            object_box=jnp.full((b, t, 4), 0.3),
            mask=jnp.ones((b, t), bool),
        )
        return priors, commands[:, -1, 0] > 0.0

    return simulate


@pytest.fixture(scope="module")
def setup():
    gan = make_params(TrajGANConfig.quick(steps=STEPS, tokens=STEPS))
    # Raw output around a reachable pose (metres, radians), so the plans are realistic.
    mean = jnp.asarray([0.35, -0.1, 0.25, 2.2, -2.2, 0.0, 0.5], jnp.float32)
    std = jnp.asarray([0.02, 0.02, 0.02, 0.05, 0.05, 0.05, 0.3], jnp.float32)
    gan = gan.replace(norm=Normalizer(mean=mean, std=std))
    cfg = IAAConfig(window=5, dim=16, heads=2, temporal_layers=1)
    params = init_params(cfg, jax.random.key(4))
    humans = jax.tree.map(jnp.asarray, random_priors(3, STEPS, seed=5, k=1))
    reward = AlignmentReward(params, embed_batch(params, humans, cfg), humans.mask, cfg, 2)
    layout = scenes.sample_layout(TASK, jax.random.key(7))
    latents = 0.5 * jax.random.normal(jax.random.key(3), (5, 8))
    return gan, reward, layout, latents


def test_evaluate_is_the_chain_run_per_candidate(setup):
    gan, reward, layout, latents = setup
    record = []
    key = jax.random.key(11)
    out = ev.evaluate(TASK, DT, _fake_simulate(record), reward, gan, layout, latents, key)
    [(layouts, commands, starts)] = record
    one_plan = jax.jit(feasible_plan_and_start, static_argnums=1)  # one candidate, unbatched
    for b in range(latents.shape[0]):
        g = jax.jit(generate)(gan, latents[b])
        plan, start = one_plan(g, DT)
        np.testing.assert_allclose(np.asarray(out.generated[b]), np.asarray(g), atol=1e-6)
        np.testing.assert_allclose(np.asarray(out.plans[b]), np.asarray(plan), atol=1e-5)
        np.testing.assert_allclose(np.asarray(out.starts[b]), np.asarray(start), atol=1e-5)
        # The simulator got the commanded plan (hand held open) from its start, in the layout.
        np.testing.assert_array_equal(
            np.asarray(commands[b, :, :6]), np.asarray(out.plans[b, :, :6])
        )
        assert not np.any(np.asarray(commands[b, :, 6])) and np.any(np.asarray(plan[:, 6]))
        np.testing.assert_array_equal(np.asarray(starts[b]), np.asarray(out.starts[b]))
        for x, y in zip(jax.tree.leaves(layouts), jax.tree.leaves(layout), strict=True):
            np.testing.assert_array_equal(np.asarray(x[b]), np.asarray(y))
    # The priors it scored are unwrapped: the flipped frames come out as the unwrapped
    # commanded rotations (the same rotations, frame 0 unflipped), not as simulated.
    rot = np.asarray(out.priors.wrist_rot)
    want = np.asarray(jax.vmap(unwrap_axis_angle)(commands[..., 3:6]))
    np.testing.assert_allclose(rot, want, atol=1e-4)
    flipped = np.asarray(_fake_simulate([])(layouts, commands, starts)[0].wrist_rot)
    assert np.abs(flipped - want).max() > 1.0
    r = reward
    ref = alignment_fitness(r.params, out.priors, r.z_human, r.mask_human, key, r.config, 2)
    np.testing.assert_array_equal(np.asarray(out.fitness), np.asarray(ref))
    assert np.isfinite(np.asarray(out.fitness)).all()
    np.testing.assert_array_equal(np.asarray(out.success), np.asarray(commands[:, -1, 0] > 0))


def test_evaluate_jit_and_no_plan_period(setup):
    gan, reward, layout, latents = setup
    key = jax.random.key(12)
    simulate = _fake_simulate([])
    host = ev.evaluate(TASK, DT, simulate, reward, gan, layout, latents, key)
    jitted = ev.evaluate_jit(TASK, DT, simulate, reward, gan, layout, latents, key)
    for a, b in zip(jax.tree.leaves(host), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
    # dt None: the paper's loop, G(v) rolled out as it is, no carried starts.
    record = []
    raw = ev.evaluate(TASK, None, _fake_simulate(record), reward, gan, layout, latents, key)
    assert raw.starts is None and record[0][2] is None
    np.testing.assert_array_equal(np.asarray(raw.plans), np.asarray(host.generated))
    with pytest.raises(ValueError, match="latents"):
        ev.evaluate(TASK, DT, simulate, reward, gan, layout, latents[0], key)
