"""TS-CEM: convergence (Python loop and lax.scan), numpy reference, no recompiles."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cia_jax.adapt import tscem
from cia_jax.adapt.tscem import TSCEM

K, D = 5, 8


def _problem(seed=0):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(D, D)))
    directions = q[:K].astype(np.float32)  # orthonormal rows
    v_init = rng.normal(size=D).astype(np.float32)
    target = v_init + 1.3 * directions[2]
    return jnp.asarray(directions), jnp.asarray(v_init), jnp.asarray(target)


def _fitness(cand, target):
    return -jnp.sum((cand - target) ** 2, axis=-1)


def test_converges_python_loop():
    directions, v_init, target = _problem()
    strat = TSCEM(num_directions=K, population=64, elites=8)
    state = strat.init(directions, v_init)
    key = jax.random.PRNGKey(0)
    for _ in range(12):
        key, sub = jax.random.split(key)
        cand, k, beta, state = strat.ask(state, sub)
        state = strat.tell(state, k, beta, _fitness(cand, target))
    assert int(jnp.round(state.mu_k)) == 2
    assert abs(float(state.mu_beta) - 1.3) < 0.05
    assert float(jnp.linalg.norm(state.mean_latent - target)) < 0.05
    assert float(jnp.linalg.norm(state.best_latent - target)) < 0.1
    assert int(state.generation) == 12
    assert all(np.isfinite(np.asarray(x)) for x in (state.mu_k, state.sigma_k, state.mu_beta))


def test_converges_under_scan_and_matches_loop():
    directions, v_init, target = _problem(1)
    strat = TSCEM(num_directions=K, population=64, elites=8, alpha=0.3)
    state0 = strat.init(directions, v_init)
    keys = jax.random.split(jax.random.PRNGKey(3), 15)

    def step(state, key):
        cand, k, beta, state = strat.ask(state, key)
        fit = _fitness(cand, target)
        return strat.tell(state, k, beta, fit), jnp.max(fit)

    final, best_per_gen = jax.jit(lambda s: jax.lax.scan(step, s, keys))(state0)
    assert int(jnp.round(final.mu_k)) == 2
    assert abs(float(final.mu_beta) - 1.3) < 0.05
    assert float(best_per_gen[-1]) > float(best_per_gen[0])
    # The same keys in a Python loop give the same distribution (float tolerance).
    state = state0
    for key in keys:
        state, _ = step(state, key)
    np.testing.assert_allclose(float(state.mu_beta), float(final.mu_beta), atol=1e-5)
    np.testing.assert_allclose(float(state.mu_k), float(final.mu_k), atol=1e-5)


def _numpy_tell(mu_k, sig_k, mu_b, sig_b, k, beta, fitness, n_elite, alpha, floor_k, floor_b):
    """Independent float64 reference: sort descending, take the first n_elite, refit."""
    fitness = np.where(np.isfinite(fitness), fitness, -np.inf)
    order = np.argsort(-fitness, kind="stable")[:n_elite]
    ke, be = k[order].astype(np.float64), beta[order].astype(np.float64)
    new = [
        alpha * mu_k + (1 - alpha) * ke.mean(),
        max(alpha * sig_k + (1 - alpha) * ke.std(), floor_k),
        alpha * mu_b + (1 - alpha) * be.mean(),
        max(alpha * sig_b + (1 - alpha) * be.std(), floor_b),
    ]
    return order, new


@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_tell_matches_numpy_reference(alpha):
    directions, v_init, _ = _problem(2)
    strat = TSCEM(num_directions=K, population=20, elites=5, alpha=alpha)
    state = strat.init(directions, v_init)
    cand, k, beta, _ = strat.ask(state, jax.random.PRNGKey(7))
    rng = np.random.default_rng(0)
    fitness = rng.normal(size=20).astype(np.float32)
    fitness[3] = np.nan  # a refused execution ranks last
    new_state = strat.tell(state, k, beta, jnp.asarray(fitness))
    order, ref = _numpy_tell(
        float(state.mu_k),
        float(state.sigma_k),
        float(state.mu_beta),
        float(state.sigma_beta),
        np.asarray(k),
        np.asarray(beta),
        fitness,
        5,
        alpha,
        strat.min_sigma_k,
        strat.min_sigma_beta,
    )
    got = [new_state.mu_k, new_state.sigma_k, new_state.mu_beta, new_state.sigma_beta]
    np.testing.assert_allclose(np.array(got, np.float64), ref, rtol=1e-5, atol=1e-6)
    assert 3 not in order
    assert int(new_state.best_k) == int(np.asarray(k)[order[0]])
    np.testing.assert_allclose(float(new_state.best_beta), np.asarray(beta)[order[0]])
    # Candidates are exactly v_init + beta * n_k with k an integer index in range.
    kk = np.asarray(k)
    assert kk.dtype == np.int32 and kk.min() >= 0 and kk.max() <= K - 1
    ref_c = np.asarray(v_init)[None] + np.asarray(beta)[:, None] * np.asarray(directions)[kk]
    np.testing.assert_allclose(np.asarray(cand), ref_c, rtol=1e-6, atol=1e-6)


def test_sampling_statistics():
    """k ~ round(N(mu_k, sigma_k)) clipped; beta ~ N(mu_beta, sigma_beta)."""
    directions, v_init, _ = _problem(3)
    strat = TSCEM(num_directions=K, population=4096, elites=5)
    state = strat.init(directions, v_init).replace(
        mu_k=jnp.float32(1.2),
        sigma_k=jnp.float32(0.7),
        mu_beta=jnp.float32(-0.4),
        sigma_beta=jnp.float32(0.25),
    )
    _, k, beta, _ = strat.ask(state, jax.random.PRNGKey(11))
    b = np.asarray(beta)
    assert abs(b.mean() + 0.4) < 0.02 and abs(b.std() - 0.25) < 0.02
    # Index probabilities against the rounded, clipped normal (scipy-free closed form).
    from math import erf, sqrt

    cdf = lambda x: 0.5 * (1 + erf((x - 1.2) / (0.7 * sqrt(2))))
    edges = [-np.inf, 0.5, 1.5, 2.5, 3.5, np.inf]
    expected = np.array([cdf(edges[i + 1]) - cdf(edges[i]) for i in range(K)])
    observed = np.bincount(np.asarray(k), minlength=K) / k.shape[0]
    np.testing.assert_allclose(observed, expected, atol=0.025)


def test_second_call_compiles_nothing():
    directions, v_init, target = _problem(4)
    strat = TSCEM(num_directions=K, population=20, elites=5)
    state = strat.init(directions, v_init)
    cand, k, beta, state = strat.ask(state, jax.random.PRNGKey(0))
    state = strat.tell(state, k, beta, _fitness(cand, target))
    sizes = (tscem._ask._cache_size(), tscem._tell._cache_size(), tscem._init._cache_size())
    # A new, equal strategy object (hash by value) and new values: no recompilation.
    strat2 = TSCEM(num_directions=K, population=20, elites=5)
    state2 = strat2.init(directions + 0.0, v_init * 2.0)
    cand, k, beta, state2 = strat2.ask(state2, jax.random.PRNGKey(1))
    strat2.tell(state2, k, beta, _fitness(cand, target))
    assert (tscem._ask._cache_size(), tscem._tell._cache_size(), tscem._init._cache_size()) == sizes


def test_bad_config_is_one_line_error():
    with pytest.raises(ValueError, match="elites"):
        TSCEM(num_directions=3, population=4, elites=5)


@functools.partial(jax.jit, static_argnums=0)
def _sliced_tell(cfg, state, k, beta, fitness):
    """`tell` as it was before the elite mask (the reference): top `cfg.elites` of the
    given candidates, plain `jnp.mean` / `jnp.std` of their `k` and `beta` (alpha = 0)."""
    fitness = jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)
    elite_fit, idx = jax.lax.top_k(fitness, cfg.elites)
    k_e, b_e = k[idx].astype(jnp.float32), beta[idx]
    improved = elite_fit[0] > state.best_fitness
    return state.replace(
        mu_k=jnp.mean(k_e),
        sigma_k=jnp.maximum(jnp.std(k_e), cfg.min_sigma_k),
        mu_beta=jnp.mean(b_e),
        sigma_beta=jnp.maximum(jnp.std(b_e), cfg.min_sigma_beta),
        best_fitness=jnp.where(improved, elite_fit[0], state.best_fitness),
        best_k=jnp.where(improved, k[idx[0]].astype(jnp.int32), state.best_k),
        best_beta=jnp.where(improved, b_e[0], state.best_beta),
        generation=state.generation + 1,
    )


def test_elite_count_as_data_equals_sliced_tell_and_compiles_once():
    """The host loop's `tell`: `m` executed candidates padded to `population` with -inf fitness
    and `elites=min(E, m)` as data equals the tell before the mask on the `m` executions
    alone (population m, elites min(E, m)) value for value, and the numpy refit; every count
    runs one compiled `tell`."""
    directions, v_init, _ = _problem(5)
    population, elites = 8, 3
    strat = TSCEM(num_directions=K, population=population, elites=elites)
    state = strat.init(directions, v_init).replace(best_fitness=jnp.float32(-0.9))
    _, k, beta, _ = strat.ask(state, jax.random.PRNGKey(3))
    rng = np.random.default_rng(1)
    fitness = rng.normal(size=population).astype(np.float32) - 1.0
    fitness[2] = -np.inf  # a refused execution
    fields = ("mu_k", "sigma_k", "mu_beta", "sigma_beta", "best_fitness", "best_k", "best_beta")
    sizes = None
    for m in range(1, population + 1):
        n, pad = min(elites, m), population - m
        kp = jnp.concatenate([k[:m], jnp.zeros(pad, jnp.int32)])
        bp = jnp.concatenate([beta[:m], jnp.zeros(pad, jnp.float32)])
        fp = jnp.asarray(np.concatenate([fitness[:m], np.full(pad, -np.inf, np.float32)]))
        got = strat.tell(state, kp, bp, fp, elites=n)
        sizes = sizes or tscem._tell._cache_size()
        sliced = TSCEM(num_directions=K, population=m, elites=n)
        ref = _sliced_tell(sliced, state, k[:m], beta[:m], jnp.asarray(fitness[:m]))
        for name in fields:
            np.testing.assert_array_equal(
                np.asarray(getattr(got, name)), np.asarray(getattr(ref, name)), f"m={m} {name}"
            )
        _, new = _numpy_tell(
            0.0,
            0.0,
            0.0,
            0.0,
            np.asarray(k[:m]),
            np.asarray(beta[:m]),
            fitness[:m],
            n,
            0.0,
            strat.min_sigma_k,
            strat.min_sigma_beta,
        )
        got4 = np.asarray([got.mu_k, got.sigma_k, got.mu_beta, got.sigma_beta], np.float64)
        np.testing.assert_allclose(got4, new, rtol=1e-5, atol=1e-6, err_msg=f"m={m}")
    # Counts 1, 2 and 3 over eight calls: one compiled `tell`.
    assert tscem._tell._cache_size() == sizes
    # A traced count (inside the caller's jit) gives the same refit.
    traced = jax.jit(lambda s, n: strat.tell(s, kp, bp, fp, elites=n))(state, 2)
    ref = strat.tell(state, kp, bp, fp, elites=2)
    np.testing.assert_array_equal(np.asarray(traced.mu_beta), np.asarray(ref.mu_beta))
    for bad in (0, elites + 1):
        with pytest.raises(ValueError, match="elites"):
            strat.tell(state, kp, bp, fp, elites=bad)
