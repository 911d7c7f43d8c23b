"""GAN inversion (Eq. 3.4.3), success confidence and semantic editing on a trained generator."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.trajgan.contact import contact_point
from cia_jax.trajgan.directions import edit, fc_matrix, semantic_directions
from cia_jax.trajgan.inversion import MAX_NORM, accepted, invert, success_confidence
from cia_jax.trajgan.train import generate


def test_success_confidence_formula_and_threshold():
    l_inv = np.array([0.0, 0.01, 0.0201, 0.05, 1.0])
    ref = 2.0 / (1.0 + np.exp(l_inv))
    np.testing.assert_allclose(success_confidence(jnp.asarray(l_inv)), ref, rtol=1e-6)
    assert float(success_confidence(0.0)) == 1.0
    # rejection at 0.99 <=> L_inv > ln(2 / 0.99 - 1) ~ 0.0201 m
    edge = np.log(2.0 / 0.99 - 1.0)
    assert bool(accepted(success_confidence(edge - 1e-4)))
    assert not bool(accepted(success_confidence(edge + 1e-4)))
    assert bool(accepted(success_confidence(0.02)))
    assert not bool(accepted(success_confidence(0.03), threshold=0.99))
    assert bool(accepted(success_confidence(0.03), threshold=0.98))


def test_inversion_reaches_eta_inside_and_rejects_outside(fixture_data, trained, compile_counter):
    _, held = fixture_data
    inside = jax.vmap(contact_point)(jnp.asarray(held[:128]))  # human contact points
    far = inside[:16] + jnp.array([0.35, 0.0, 0.25])  # 43 cm away, outside the data
    targets = jnp.concatenate([inside, far])
    res = invert(trained, targets, jax.random.key(0), pool=128)
    assert res.v.shape == (144, 8) and res.loss.shape == (144,) and res.steps.shape == (144,)
    loss = np.asarray(res.loss)
    assert np.all(np.isfinite(loss))
    assert np.mean(loss[:128] <= 0.02) >= 0.95
    assert np.all(np.asarray(accepted(res.confidence))[:128] == (loss[:128] <= 0.0201))
    assert np.all(~np.asarray(accepted(res.confidence[128:])))  # far targets rejected
    # the reported loss is |VE - C(G(v))| of the returned latent, which stays in the ball
    c = jax.vmap(lambda v: contact_point(generate(trained, v)))(res.v)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(c - targets), axis=1), loss, atol=1e-4)
    assert float(jnp.linalg.norm(res.v, axis=1).max()) <= MAX_NORM + 1e-4
    assert int(res.steps.max()) <= 1000
    shifted = targets + 0.001
    with compile_counter as cc:
        res2 = invert(trained, shifted, jax.random.key(1), eta=0.015, pool=128)
        jax.block_until_ready(res2)
    assert cc.count == 0


def test_gradient_steps_do_the_work_from_poor_starts(fixture_data, trained):
    _, held = fixture_data
    # 128 held-out targets: the fraction reached is a rate, and on 32 it moved with the CPU's
    # numerics (the fixture generator is trained in float32 here): 0.84 / 0.91 / 0.91 / 0.91 on
    # the four 32-target slices on a Zen 5 (AVX-512) machine, 0.89 on all 128, >= 0.9 on the
    # first slice on Zen 3; the bank alone reaches 0.00-0.06 on each.
    targets = jax.vmap(contact_point)(jnp.asarray(held[128:256]))
    # a bank of 4 latents: starts are far from most targets, Adam has to close the gap
    coarse = invert(trained, targets, jax.random.key(2), restarts=2, max_steps=0, bank_size=4)
    res = invert(trained, targets, jax.random.key(2), restarts=2, bank_size=4)
    assert np.mean(np.asarray(coarse.loss) <= 0.02) < 0.25
    assert np.mean(np.asarray(res.loss) <= 0.02) >= 0.8
    assert np.all(np.asarray(res.loss) <= np.asarray(coarse.loss) + 1e-6)
    assert int(res.steps.max()) > 0


def test_editing_along_a_found_direction_moves_contact_monotonically(trained):
    n = semantic_directions(fc_matrix(trained), 3)
    betas = jnp.linspace(0.0, 1.5, 7)
    found = 0
    for seed in range(4):
        v0 = jax.random.normal(jax.random.key(100 + seed), (8,))
        for k in range(3):
            c = np.asarray(
                jax.vmap(lambda b, k=k, v0=v0: contact_point(generate(trained, edit(v0, n[k], b))))(
                    betas
                )
            )
            disp = c[-1] - c[0]
            proj = (c - c[0]) @ disp / np.linalg.norm(disp)
            if np.linalg.norm(disp) > 0.02 and np.all(np.diff(proj) > 0):
                found += 1
                break
    assert found >= 3  # for at least 3 of 4 latents one of the top-3 directions is monotone
