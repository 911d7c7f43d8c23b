"""TrajGAN training: jitted step, chunks in lax.scan, orbax resume, save/load, distribution match."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.trajgan.contact import contact_point
from cia_jax.trajgan.metrics import mmd_rbf, trajectory_mmd_test
from cia_jax.trajgan.model import TrajGANConfig
from cia_jax.trajgan.train import (
    generate,
    init_state,
    load_params,
    save_params,
    train,
    train_chunk,
    train_step,
)

TINY = TrajGANConfig.quick(num_steps=40, chunk=20, batch_size=16, checkpoint_every=1)


def test_train_step_and_chunk_are_pure_and_compile_once(fixture_data, compile_counter):
    tr, _ = fixture_data
    data = jnp.asarray(tr[:64])
    state = init_state(TINY, data, jax.random.key(0))
    step = jax.jit(functools.partial(train_step, TINY))
    s1, m = step(state, data[:16], jax.random.key(1))
    assert int(s1.step) == 1
    assert all(np.isfinite(float(v)) for v in m.values())
    assert set(m) >= {"d_loss", "g_loss", "dc_loss", "r1", "r1_c"}
    s1b, _ = step(state, data[:16], jax.random.key(1))  # pure: same inputs, same outputs
    jax.tree.map(np.testing.assert_array_equal, s1.g_params, s1b.g_params)
    chunk = jax.jit(functools.partial(train_chunk, TINY))
    s2, m2 = chunk(state, data, jax.random.key(2))
    assert int(s2.step) == TINY.chunk
    with compile_counter as cc:
        s3, _ = chunk(s2, data, jax.random.key(3))
        jax.block_until_ready(s3)
    assert cc.count == 0


def test_checkpoint_resume_equals_uninterrupted_run(fixture_data, tmp_path):
    data = jnp.asarray(fixture_data[0][:64])
    key = jax.random.key(7)
    full = train(TINY, data, key, log=False)
    half = TrajGANConfig.quick(num_steps=20, chunk=20, batch_size=16, checkpoint_every=1)
    train(half, data, key, workdir=tmp_path, log=False)
    assert (tmp_path / "checkpoints").is_dir()
    resumed = train(TINY, data, key, workdir=tmp_path, log=False)
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, atol=1e-6), full.generator, resumed.generator
    )
    other = TrajGANConfig.quick(num_steps=40, chunk=20, batch_size=16, lr_g=1e-4)
    with pytest.raises(ValueError, match="different TrajGANConfig"):
        train(other, data, key, workdir=tmp_path, log=False)


def test_save_load_roundtrip_and_generate(fixture_data, tmp_path, trained):
    path = save_params(tmp_path / "gan", trained)
    loaded = load_params(path)
    assert loaded.config == trained.config
    v = jax.random.normal(jax.random.key(0), (5, 8))
    gen = jax.jit(jax.vmap(lambda z: generate(trained, z)))
    a, b = gen(v), jax.vmap(lambda z: generate(loaded, z))(v)
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert a.shape == (5, trained.config.steps, 7) and np.all(np.isfinite(np.asarray(a)))
    assert float(a[..., 6].min()) >= 0.0 and float(a[..., 6].max()) <= 1.0
    with pytest.raises(FileNotFoundError, match="not a TrajGAN params directory"):
        load_params(tmp_path / "nothing")


def test_bad_data_shape_is_refused():
    with pytest.raises(ValueError, match=r"expected \[N,64,7\]"):
        init_state(TINY, jnp.zeros((4, 32, 7)), jax.random.key(0))


def test_mmd_matches_numpy_reference():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(20, 5)), rng.normal(size=(30, 5)) + 0.5
    h = 1.7
    k = lambda a, b: np.exp(-((a[:, None] - b[None]) ** 2).sum(-1) / (2 * h * h))
    ref = np.sqrt(k(x, x).mean() + k(y, y).mean() - 2 * k(x, y).mean())
    np.testing.assert_allclose(mmd_rbf(jnp.asarray(x), jnp.asarray(y), h), ref, rtol=1e-4)


def test_generated_trajectories_match_held_out_distribution(fixture_data, trained):
    _, held = fixture_data
    v = jax.random.normal(jax.random.key(11), (held.shape[0], 8))
    gen = jax.vmap(lambda z: generate(trained, z))(v)
    stats = trajectory_mmd_test(gen, jnp.asarray(held), trained.norm.mean, trained.norm.std)
    print({k: float(x) for k, x in stats.items()})
    assert float(stats["mmd_gen"]) < 2.0 * float(stats["mmd_base"])
    # and the generator is not collapsed: its contact points spread like the human ones
    c_gen = np.asarray(jax.vmap(contact_point)(gen))
    c_real = np.asarray(jax.vmap(contact_point)(jnp.asarray(held)))
    assert np.all(np.abs(c_gen.mean(0) - c_real.mean(0)) < 0.02)
    assert np.all(c_gen.std(0) > 0.3 * c_real.std(0))
