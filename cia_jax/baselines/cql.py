"""Conservative Q-learning (Kumar et al. 2020), offline, continuous actions, in JAX / optax.

Variant: CQL(H) with a *deterministic* actor (a TD3-style actor `pi(s) = tanh(MLP(s))` in
the normalised action box `[-1, 1]^A`, trained to maximise `min(Q1, Q2)(s, pi(s))`) and twin
critics with Polyak-averaged target networks. Per critic `i`:

    L_i = 1/2 E_D[(Q_i(s, a) - y)^2] + alpha * E_D[ logsumexp_a Q_i(s, .) - Q_i(s, a) ],
    y   = r + gamma * (1 - done) * min_j Q'_j(s', pi'(s')),

where `logsumexp_a Q(s, .) = log integral_{[-1,1]^A} exp(Q(s, a)) da` is estimated by importance
sampling (`sampled_logsumexp`) from two proposals with `n_samples` draws each: the uniform
density on the box and a Gaussian of std `sample_std` around the actor's action (Kumar et al.'s
"CQL(H) with importance-sampled actions"; a deterministic actor has no density of its own, so
the Gaussian supplies one). The estimate is `log mean_j exp(Q(a_j) - log p(a_j))` over all
draws, whose argument is an unbiased estimate of the integral.

Pure functions over pytrees: `init(config, key, obs_dim, act_dim) -> CQLState`,
`update(config, state, batch, key) -> (state, metrics)` (jitted, `config` static),
`train(config, data, key) -> (state, metrics)` runs `config.steps` updates on minibatches drawn
on device inside one `lax.scan`. `batch` / `data` are dicts of arrays `obs [B, O]`,
`act [B, A]` (already in `[-1, 1]`), `rew [B]`, `next_obs [B, O]`, `done [B]`; `Scaling`
maps physical observations and actions to those units.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from cia_jax.baselines.policy import MLP


@dataclasses.dataclass(frozen=True)
class CQLConfig:
    """CQL hyperparameters (hashable; a jit static argument)."""

    hidden: tuple[int, ...] = (128, 128)
    gamma: float = 0.95
    tau: float = 0.005  # Polyak rate of the target networks
    lr_q: float = 3e-4
    lr_pi: float = 3e-4
    alpha: float = 1.0  # weight of the conservative term (0: plain off-policy actor-critic)
    n_samples: int = 10  # draws per proposal in the logsumexp estimate
    sample_std: float = 0.3  # std of the actor-centred proposal (normalised action units)
    batch: int = 256
    steps: int = 5000


@struct.dataclass
class CQLState:
    """Parameters (twin critics stacked on a leading axis of 2), targets, optimiser states."""

    q: dict
    q_target: dict
    pi: dict
    pi_target: dict
    q_opt: optax.OptState
    pi_opt: optax.OptState
    step: jax.Array


@struct.dataclass
class Scaling:
    """Physical units <-> network units: z-scored observations, actions mapped to [-1, 1]."""

    obs_mean: jax.Array
    obs_std: jax.Array
    act_lo: jax.Array
    act_hi: jax.Array

    def obs(self, o: jax.Array) -> jax.Array:
        return (o - self.obs_mean) / self.obs_std

    def act(self, a: jax.Array) -> jax.Array:
        return 2.0 * (a - self.act_lo) / (self.act_hi - self.act_lo) - 1.0

    def unact(self, u: jax.Array) -> jax.Array:
        return self.act_lo + (u + 1.0) * 0.5 * (self.act_hi - self.act_lo)


def fit_scaling(obs: jax.Array, act: jax.Array, margin: float = 0.1) -> Scaling:
    """`Scaling` of physical `obs [N, O]` and `act [N, A]`; the action box is the data range
    widened by `margin` of its width on both sides."""
    lo, hi = act.min(0), act.max(0)
    w = jnp.maximum(hi - lo, 1e-4)
    return Scaling(obs.mean(0), jnp.maximum(obs.std(0), 1e-6), lo - margin * w, hi + margin * w)


def _q_net(config: CQLConfig) -> MLP:
    return MLP((*config.hidden, 1), "relu")


def _pi_net(config: CQLConfig, act_dim: int) -> MLP:
    return MLP((*config.hidden, act_dim), "relu")


def q_values(config: CQLConfig, q: dict, obs: jax.Array, act: jax.Array) -> jax.Array:
    """`[2, ...]` twin Q values of `obs [..., O]`, `act [..., A]`."""
    x = jnp.concatenate([obs, act], axis=-1)
    return jax.vmap(lambda p: _q_net(config).apply(p, x)[..., 0])(q)


def actor(config: CQLConfig, pi: dict, obs: jax.Array) -> jax.Array:
    """Deterministic action `[..., A]` in `[-1, 1]` of `obs [..., O]`."""
    act_dim = pi["params"][f"fc{len(config.hidden)}"]["bias"].shape[0]
    return jnp.tanh(_pi_net(config, act_dim).apply(pi, obs))


def init(config: CQLConfig, key: jax.Array, obs_dim: int, act_dim: int) -> CQLState:
    """Fresh state: critics and actor initialised, targets equal to them."""
    kq, kp = jax.random.split(key)
    x = jnp.zeros((1, obs_dim + act_dim))
    q = jax.vmap(lambda k: _q_net(config).init(k, x))(jax.random.split(kq, 2))
    pi = _pi_net(config, act_dim).init(kp, jnp.zeros((1, obs_dim)))
    q_opt = optax.adam(config.lr_q).init(q)
    pi_opt = optax.adam(config.lr_pi).init(pi)
    return CQLState(q, q, pi, pi, q_opt, pi_opt, jnp.zeros((), jnp.int32))


def td_target(config: CQLConfig, state: CQLState, batch: dict) -> jax.Array:
    """`[B]` Bellman target `r + gamma (1 - done) min_j Q'_j(s', pi'(s'))` (no gradient)."""
    a2 = actor(config, state.pi_target, batch["next_obs"])
    q2 = q_values(config, state.q_target, batch["next_obs"], a2).min(axis=0)
    return jax.lax.stop_gradient(batch["rew"] + config.gamma * (1.0 - batch["done"]) * q2)


def proposal_samples(config: CQLConfig, centre: jax.Array, key: jax.Array):
    """Draws of the two proposals for every row of `centre [B, A]` (the actor's actions).

    Returns:
      `(actions [2N, B, A], log_density [2N, B])`: `N = n_samples` uniform draws on
      `[-1, 1]^A`, then `N` Gaussian draws of std `sample_std` around `centre`.
    """
    b, a = centre.shape
    n, s = config.n_samples, config.sample_std
    ku, kg = jax.random.split(key)
    uni = jax.random.uniform(ku, (n, b, a), minval=-1.0, maxval=1.0)
    lp_uni = jnp.full((n, b), -a * jnp.log(2.0))
    eps = jax.random.normal(kg, (n, b, a))
    gau = centre[None] + s * eps
    lp_gau = jnp.sum(-0.5 * eps**2 - jnp.log(s) - 0.5 * jnp.log(2 * jnp.pi), axis=-1)
    return jnp.concatenate([uni, gau]), jnp.concatenate([lp_uni, lp_gau])


def sampled_logsumexp(q_samples: jax.Array, log_density: jax.Array) -> jax.Array:
    """Importance-sampled `log integral exp(Q(a)) da` from `Q(a_j)` and `log p(a_j)`,
    both `[M, ...]` (samples on axis 0): `log mean_j exp(Q(a_j) - log p(a_j))`."""
    m = q_samples.shape[0]
    return jax.nn.logsumexp(q_samples - log_density, axis=0) - jnp.log(m)


def critic_loss(config: CQLConfig, q: dict, state: CQLState, batch: dict, key: jax.Array):
    """`(loss, metrics)` of the twin critics `q` on `batch` (see module)."""
    y = td_target(config, state, batch)
    q_data = q_values(config, q, batch["obs"], batch["act"])  # [2, B]
    bellman = 0.5 * jnp.mean((q_data - y[None]) ** 2, axis=1)  # [2]
    centre = jax.lax.stop_gradient(actor(config, state.pi, batch["obs"]))
    acts, logp = proposal_samples(config, centre, key)
    obs = jnp.broadcast_to(batch["obs"][None], (acts.shape[0], *batch["obs"].shape))
    q_s = jax.vmap(lambda o, a: q_values(config, q, o, a), out_axes=1)(obs, acts)  # [2, M, B]
    lse = jax.vmap(sampled_logsumexp, in_axes=(0, None))(q_s, logp)  # [2, B]
    gap = jnp.mean(lse - q_data, axis=1)  # [2]
    loss = jnp.sum(bellman + config.alpha * gap)
    return loss, {
        "bellman": jnp.mean(bellman),
        "cql_gap": jnp.mean(gap),
        "q_data": jnp.mean(q_data),
    }


def actor_loss(config: CQLConfig, pi: dict, state: CQLState, batch: dict) -> jax.Array:
    """`-E_D[min_j Q_j(s, pi(s))]`."""
    return -jnp.mean(
        q_values(config, state.q, batch["obs"], actor(config, pi, batch["obs"])).min(0)
    )


def _polyak(tau, target, online):
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


@functools.partial(jax.jit, static_argnames=("config",))
def update(config: CQLConfig, state: CQLState, batch: dict, key: jax.Array):
    """One critic step, one actor step, one target update. Returns `(state, metrics)`."""
    (lq, m), gq = jax.value_and_grad(critic_loss, argnums=1, has_aux=True)(
        config, state.q, state, batch, key
    )
    uq, q_opt = optax.adam(config.lr_q).update(gq, state.q_opt, state.q)
    state = state.replace(q=optax.apply_updates(state.q, uq), q_opt=q_opt)
    lp, gp = jax.value_and_grad(actor_loss, argnums=1)(config, state.pi, state, batch)
    up, pi_opt = optax.adam(config.lr_pi).update(gp, state.pi_opt, state.pi)
    state = state.replace(pi=optax.apply_updates(state.pi, up), pi_opt=pi_opt)
    state = state.replace(
        q_target=_polyak(config.tau, state.q_target, state.q),
        pi_target=_polyak(config.tau, state.pi_target, state.pi),
        step=state.step + 1,
    )
    return state, {**m, "critic_loss": lq, "actor_loss": lp}


@functools.partial(jax.jit, static_argnames=("config",))
def train(config: CQLConfig, data: dict, key: jax.Array, state: CQLState | None = None):
    """`config.steps` updates on minibatches of `data` (uniform with replacement).

    Returns:
      `(state, metrics)`, metrics averaged over the last 10% of the steps.
    """
    n, obs_dim = data["obs"].shape
    k_init, k_run = jax.random.split(key)
    if state is None:
        state = init(config, k_init, obs_dim, data["act"].shape[1])

    def step(s, k):
        k_idx, k_up = jax.random.split(k)
        idx = jax.random.randint(k_idx, (min(config.batch, n),), 0, n)
        return update(config, s, jax.tree.map(lambda x: x[idx], data), k_up)

    state, hist = jax.lax.scan(step, state, jax.random.split(k_run, config.steps))
    tail = max(config.steps // 10, 1)
    return state, jax.tree.map(lambda h: jnp.mean(h[-tail:]), hist)


def physical_policy(config: CQLConfig, state: CQLState, scaling: Scaling):
    """`fn(obs [O]) -> action [A]` in physical units (for `cia_jax.baselines.policy.rollout`)."""
    return lambda o: scaling.unact(actor(config, state.pi, scaling.obs(o)))


def make_dataset(obs, act, rew, next_obs, done, scaling: Scaling) -> dict:
    """Network-unit data dict from physical arrays (`[N, O]`, `[N, A]`, `[N]`, `[N, O]`, `[N]`)."""
    f = lambda x: jnp.asarray(np.asarray(x), jnp.float32)
    return {
        "obs": scaling.obs(f(obs)),
        "act": jnp.clip(scaling.act(f(act)), -1.0, 1.0),
        "rew": f(rew),
        "next_obs": scaling.obs(f(next_obs)),
        "done": f(done),
    }


__all__ = [
    "CQLConfig",
    "CQLState",
    "Scaling",
    "fit_scaling",
    "init",
    "update",
    "train",
    "q_values",
    "actor",
    "td_target",
    "critic_loss",
    "actor_loss",
    "proposal_samples",
    "sampled_logsumexp",
    "physical_policy",
    "make_dataset",
]
