"""CQL's learning signal against known answers: the sampled logsumexp against numerical
integration, the Bellman backup against numpy value iteration, and the conservative term
lowering Q on out-of-distribution actions of a small MDP whose Q* is known."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

from cia_jax.baselines import cql

# A 4-state cycle s -> s+1 (mod 4), 1-d action in [-1, 1]:
#   r(s, a) = R[s] - (a - A_STAR[s])^2, so Q*(s, a) = R[s] - (a - A_STAR[s])^2 + gamma V*(s+1).
R = np.array([0.0, 1.0, -0.5, 0.5])
A_STAR = np.array([0.5, -0.4, 0.0, 0.7])
GAMMA = 0.5
N_S = 4


def value_iteration(gamma=GAMMA, iters=200):
    """numpy reference: V*(s) by value iteration over a fine action grid; Q*(s, a)."""
    grid = np.linspace(-1, 1, 2001)
    v = np.zeros(N_S)
    r = R[:, None] - (grid[None, :] - A_STAR[:, None]) ** 2  # [S, grid]
    nxt = (np.arange(N_S) + 1) % N_S
    for _ in range(iters):
        v = np.max(r + gamma * v[nxt][:, None], axis=1)
    return v, lambda s, a: R[s] - (a - A_STAR[s]) ** 2 + gamma * v[nxt[s]]


def make_data(key, n_per_state, spread=None):
    """Transitions; actions uniform on [-1, 1], or A_STAR + U(-spread, spread)."""
    s = np.repeat(np.arange(N_S), n_per_state)
    u = np.asarray(jax.random.uniform(key, (s.size,), minval=-1.0, maxval=1.0))
    a = u if spread is None else np.clip(A_STAR[s] + spread * u, -1, 1)
    eye = np.eye(N_S, dtype=np.float32)
    return {
        "obs": jnp.asarray(eye[s]),
        "act": jnp.asarray(a[:, None], jnp.float32),
        "rew": jnp.asarray(R[s] - (a - A_STAR[s]) ** 2, jnp.float32),
        "next_obs": jnp.asarray(eye[(s + 1) % N_S]),
        "done": jnp.zeros(s.size, jnp.float32),
    }


CFG = cql.CQLConfig(
    hidden=(32, 32), gamma=GAMMA, lr_q=2e-3, lr_pi=2e-3, tau=0.05, batch=128, steps=1500
)


def q_grid(cfg, state, a_grid):
    eye = jnp.eye(N_S)
    obs = jnp.repeat(eye, a_grid.size, axis=0)
    act = jnp.tile(jnp.asarray(a_grid, jnp.float32), N_S)[:, None]
    return np.asarray(cql.q_values(cfg, state.q, obs, act).min(0)).reshape(N_S, a_grid.size)


def test_sampled_logsumexp_matches_quadrature():
    q = lambda a: 1.0 - 3.0 * (a - 0.2) ** 2
    ref = np.log(integrate.quad(lambda a: np.exp(q(a)), -1, 1)[0])
    cfg = dataclasses.replace(CFG, n_samples=20000, sample_std=0.4)
    acts, logp = cql.proposal_samples(cfg, jnp.array([[0.2]]), jax.random.PRNGKey(0))
    est = jax.jit(cql.sampled_logsumexp)(q(acts[..., 0]), logp)
    np.testing.assert_allclose(float(est[0]), ref, atol=0.02)


def test_td_target_formula():
    state = cql.init(CFG, jax.random.PRNGKey(1), N_S, 1)
    batch = make_data(jax.random.PRNGKey(2), 8)
    batch["done"] = batch["done"].at[::3].set(1.0)
    y = cql.td_target(CFG, state, batch)
    a2 = cql.actor(CFG, state.pi_target, batch["next_obs"])
    q2 = np.asarray(cql.q_values(CFG, state.q_target, batch["next_obs"], a2)).min(0)
    ref = np.asarray(batch["rew"]) + GAMMA * (1 - np.asarray(batch["done"])) * q2
    np.testing.assert_allclose(np.asarray(y), ref, rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def trained():
    data_full = make_data(jax.random.PRNGKey(3), 200)
    data_narrow = make_data(jax.random.PRNGKey(4), 200, spread=0.15)
    plain = dataclasses.replace(CFG, alpha=0.0)
    cons = dataclasses.replace(CFG, alpha=1.0)
    return {
        "full": cql.train(plain, data_full, jax.random.PRNGKey(5))[0],
        "narrow0": cql.train(plain, data_narrow, jax.random.PRNGKey(5))[0],
        "narrow1": cql.train(cons, data_narrow, jax.random.PRNGKey(5))[0],
    }


def test_bellman_backup_matches_value_iteration(trained):
    """alpha = 0, full action coverage: Q converges to numpy's Q*, the actor to argmax."""
    _, qstar = value_iteration()
    grid = np.linspace(-0.9, 0.9, 7)
    ref = np.array([[qstar(s, a) for a in grid] for s in range(N_S)])
    got = q_grid(CFG, trained["full"], grid)
    np.testing.assert_allclose(got, ref, atol=0.05)
    pi = np.asarray(cql.actor(CFG, trained["full"].pi, jnp.eye(N_S)))[:, 0]
    np.testing.assert_allclose(pi, A_STAR, atol=0.1)


def test_conservative_term_lowers_ood_q(trained):
    """Data only within +-0.15 of A_STAR: with alpha = 1 the Q of far actions drops well
    below Q* (and below the alpha = 0 fit), while in-distribution Q stays close to Q*."""
    _, qstar = value_iteration()
    ood = np.clip(A_STAR + np.where(A_STAR > 0, -1.2, 1.2), -1, 1)  # >= 0.7 away from the data
    cfg = CFG
    eye = jnp.eye(N_S)
    q_of = lambda st, a: np.asarray(
        cql.q_values(cfg, st.q, eye, jnp.asarray(a, jnp.float32)[:, None]).min(0)
    )
    q_star_ood = np.array([qstar(s, ood[s]) for s in range(N_S)])
    q_star_in = np.array([qstar(s, A_STAR[s]) for s in range(N_S)])
    q1_ood, q0_ood = q_of(trained["narrow1"], ood), q_of(trained["narrow0"], ood)
    q1_in = q_of(trained["narrow1"], A_STAR)
    assert np.all(q1_ood < q_star_ood - 0.5), (q1_ood, q_star_ood)
    assert np.all(q1_ood < q0_ood - 0.3), (q1_ood, q0_ood)
    np.testing.assert_allclose(q1_in, q_star_in, atol=0.25)
    assert np.all(q1_in - q1_ood > q_star_in - q_star_ood + 0.5)  # the in/out gap widens
