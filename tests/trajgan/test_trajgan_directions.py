"""Semantic directions (Eq. 3.4.4-3.4.6) against numpy.linalg.eigh."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.trajgan.directions import direction_strengths, edit, fc_matrix, semantic_directions
from cia_jax.trajgan.model import Generator, TrajGANConfig


def test_semantic_directions_equal_numpy_eigh_up_to_sign(compile_counter):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(64, 8)) * np.linspace(3.0, 0.2, 8)  # distinct eigenvalues
    f = jax.jit(semantic_directions, static_argnums=1)
    n = np.asarray(f(jnp.asarray(a, jnp.float32), 3))
    evals, evecs = np.linalg.eigh(a.T @ a)
    ref = evecs[:, ::-1][:, :3].T
    assert n.shape == (3, 8) and np.all(np.isfinite(n))
    for k in range(3):
        s = np.sign(n[k] @ ref[k])
        np.testing.assert_allclose(n[k], s * ref[k], atol=1e-4)
        assert n[k][np.argmax(np.abs(n[k]))] > 0  # sign convention
    np.testing.assert_allclose(n @ n.T, np.eye(3), atol=1e-5)
    np.testing.assert_allclose(
        direction_strengths(jnp.asarray(a, jnp.float32), 3), evals[::-1][:3], rtol=1e-4
    )
    # the top direction maximises |A n| over unit vectors (Eq. 3.4.4)
    probes = rng.normal(size=(2000, 8))
    probes /= np.linalg.norm(probes, axis=1, keepdims=True)
    assert np.linalg.norm(a @ n[0]) >= np.linalg.norm(probes @ a.T, axis=1).max() - 1e-4
    with compile_counter as cc:
        jax.block_until_ready(f(jnp.asarray(rng.normal(size=(64, 8)), jnp.float32), 3))
    assert cc.count == 0


def test_fc_matrix_is_first_layer_affine_map_and_edit():
    config = TrajGANConfig.quick()
    gen = Generator(config)
    variables = gen.init(jax.random.key(0), jnp.zeros(8))

    class P:
        generator = variables

    a = fc_matrix(P)
    assert a.shape == (config.fc_widths[0], 8)
    v = jax.random.normal(jax.random.key(1), (8,))
    _, inter = gen.apply(variables, v, capture_intermediates=lambda m, _: m.name == "fc0")
    y = inter["intermediates"]["fc0"]["__call__"][0]
    b = variables["params"]["fc0"]["bias"]
    np.testing.assert_allclose(y, a @ v + b, atol=1e-5)  # G_fc's first map is y = A v + b
    n = semantic_directions(a, 1)[0]
    np.testing.assert_allclose(edit(v, n, 0.7), v + 0.7 * n, atol=1e-7)
    vb = jnp.stack([v, -v])
    np.testing.assert_allclose(
        edit(vb, n, jnp.array([1.0, 2.0])), vb + jnp.array([[1.0], [2.0]]) * n
    )
