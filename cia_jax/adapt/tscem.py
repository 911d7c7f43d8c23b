"""TS-CEM: the Cross-Entropy Method over trajectory semantics (Sec. 3.4.3, Algorithm 1).

Every candidate edits the inverted latent `v_init` along one semantic direction of TrajGAN:

    k ~ N(mu_k, sigma_k), rounded to the nearest integer and clipped to [0, K - 1],
    beta ~ N(mu_beta, sigma_beta),
    v = v_init + beta * n_k.

After the candidates are executed and scored, the `elites` best (highest fitness) refit
`mu_k, sigma_k, mu_beta, sigma_beta` as the sample mean and standard deviation (ddof = 0) of
the elites' `k` and `beta`, with a floor on each standard deviation and an optional smoothing
`alpha` (new = alpha * old + (1 - alpha) * fitted; alpha = 0 is plain CEM).

The elite count of one `tell` may also be passed as data, `tell(..., elites=n)` with
`1 <= n <= TSCEM.elites`: the top `TSCEM.elites` are taken and only the first `n`
(a mask) refit the distribution, so one compiled `tell` serves every count. The host loop
needs this: it refits on the executed candidates, fewer than planned when the safety checks
refuse some, and pads them to `population` with `-inf` fitness (which ranks last, ties towards
the lower index, so the real ones come first).

Fitness is "higher is better". With the paper's alignment reward (Eq. reward), the fitness
of an execution is the *negative* alignment distance, `-sum_t ||z^r_t - z^h_t||^2`, so that
the elites are the executions closest to the human demonstration. Non-finite fitness (for
example a trajectory the safety checks refused, scored as NaN or -inf) ranks last.

Paper defaults: 20 samples per iteration, 5 elites, 2 iterations; any population works.

The strategy object is a frozen dataclass holding only static structure; it hashes by value,
so two equal instances share compiled code. State is a `flax.struct.dataclass`:

    strategy = TSCEM(num_directions=K)
    state = strategy.init(directions, v_init)
    cand, k, beta, state = strategy.ask(state, key)
    state = strategy.tell(state, k, beta, fitness)            # or elites=n (data)
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class TSCEMState:
    """Search distribution and bookkeeping of TS-CEM (all arrays; scalars are `[]`).

    Attributes:
      mu_k, sigma_k: mean and std of the (continuous) direction index distribution.
      mu_beta, sigma_beta: mean and std of the editing scale distribution.
      directions: `[K, D]` unit semantic directions `n_k` (D = 8 latent dims).
      v_init: `[D]` latent from GAN inversion.
      best_fitness: best fitness told so far (-inf before the first `tell`).
      best_k: `[]` int32 direction index of the best candidate.
      best_beta: editing scale of the best candidate.
      generation: `[]` int32 number of `tell` calls.
    """

    mu_k: jax.Array
    sigma_k: jax.Array
    mu_beta: jax.Array
    sigma_beta: jax.Array
    directions: jax.Array
    v_init: jax.Array
    best_fitness: jax.Array
    best_k: jax.Array
    best_beta: jax.Array
    generation: jax.Array

    @property
    def best_latent(self) -> jax.Array:
        """`[D]` latent of the best candidate told so far (`v_init` before any)."""
        return self.v_init + self.best_beta * self.directions[self.best_k]

    @property
    def mean_latent(self) -> jax.Array:
        """`[D]` latent at the distribution mean: `v_init + mu_beta * n_round(mu_k)`."""
        k = _round_clip(self.mu_k, self.directions.shape[0])
        return self.v_init + self.mu_beta * self.directions[k]


def _round_clip(k: jax.Array, num_directions: int) -> jax.Array:
    return jnp.clip(jnp.round(k), 0, num_directions - 1).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class TSCEM:
    """Static configuration of TS-CEM (hashable by value; safe as a jit static argument).

    Attributes:
      num_directions: K, number of semantic directions.
      population: candidates per iteration (paper: 20).
      elites: elites refitting the distribution (paper: 5).
      init_sigma_beta: initial std of the editing scale (latent units).
      init_mu_beta: initial mean of the editing scale.
      min_sigma_k: floor on sigma_k (index units), keeps some exploration across directions.
      min_sigma_beta: floor on sigma_beta.
      alpha: smoothing of the refit, in [0, 1); 0 replaces the distribution by the elite fit.
    """

    num_directions: int
    population: int = 20
    elites: int = 5
    init_sigma_beta: float = 1.0
    init_mu_beta: float = 0.0
    min_sigma_k: float = 0.1
    min_sigma_beta: float = 0.01
    alpha: float = 0.0

    def __post_init__(self):
        if self.num_directions < 1:
            raise ValueError(f"TSCEM: num_directions must be >= 1, got {self.num_directions}")
        if not 1 <= self.elites <= self.population:
            raise ValueError(
                f"TSCEM: need 1 <= elites <= population, got {self.elites}, {self.population}"
            )
        if not 0.0 <= self.alpha < 1.0:
            raise ValueError(f"TSCEM: alpha must be in [0, 1), got {self.alpha}")

    def init(self, directions: jax.Array, v_init: jax.Array) -> TSCEMState:
        """Initial state: `mu_k` at the middle index, `sigma_k = K / 2` (broad over directions).

        Args:
          directions: `[K, D]` semantic directions (rows `n_k`).
          v_init: `[D]` inverted latent.
        """
        return _init(self, jnp.asarray(directions, jnp.float32), jnp.asarray(v_init, jnp.float32))

    def ask(self, state: TSCEMState, key: jax.Array):
        """Samples `population` candidates.

        Returns:
          `(candidates [P, D], k [P] int32, beta [P], state)`; the state is returned unchanged
          (kept in the signature for the evosax-style ask/tell loop).
        """
        return _ask(self, state, key)

    def tell(
        self,
        state: TSCEMState,
        k: jax.Array,
        beta: jax.Array,
        fitness: jax.Array,
        elites: int | jax.Array | None = None,
    ) -> TSCEMState:
        """Refits the distribution to the top-`elites` candidates by fitness (higher wins).

        Args:
          state: current state.
          k: `[P]` direction indices returned by `ask`.
          beta: `[P]` editing scales returned by `ask`.
          fitness: `[P]` fitness (negative alignment distance); non-finite ranks last.
          elites: elites of this call, `1 <= n <= self.elites`, as data (an int or an
            int `[]` array; traced values are clipped into the range): every count runs the
            same compiled `tell`. None: `self.elites`.

        Raises:
          ValueError: a concrete `elites` outside `[1, self.elites]`.
        """
        if elites is None:
            elites = self.elites
        else:
            try:
                n = int(elites)
            except jax.errors.ConcretizationTypeError:  # traced: clipped in `_tell_impl`
                n = None
            if n is not None and not 1 <= n <= self.elites:
                raise ValueError(f"TSCEM.tell: elites must be in [1, {self.elites}], got {n}")
        return _tell(self, state, k, beta, fitness, jnp.asarray(elites, jnp.int32))


def _init_impl(cfg: TSCEM, directions: jax.Array, v_init: jax.Array) -> TSCEMState:
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    return TSCEMState(
        mu_k=f32((cfg.num_directions - 1) / 2.0),
        sigma_k=f32(max(cfg.num_directions / 2.0, cfg.min_sigma_k)),
        mu_beta=f32(cfg.init_mu_beta),
        sigma_beta=f32(max(cfg.init_sigma_beta, cfg.min_sigma_beta)),
        directions=directions,
        v_init=v_init,
        best_fitness=f32(-jnp.inf),
        best_k=jnp.asarray(0, jnp.int32),
        best_beta=f32(0.0),
        generation=jnp.asarray(0, jnp.int32),
    )


def _ask_impl(cfg: TSCEM, state: TSCEMState, key: jax.Array):
    key_k, key_b = jax.random.split(key)
    raw_k = state.mu_k + state.sigma_k * jax.random.normal(key_k, (cfg.population,))
    k = _round_clip(raw_k, cfg.num_directions)
    beta = state.mu_beta + state.sigma_beta * jax.random.normal(key_b, (cfg.population,))
    candidates = state.v_init[None, :] + beta[:, None] * state.directions[k]
    return candidates, k, beta, state


def _masked_mean_std(x: jax.Array, mask: jax.Array, count: jax.Array):
    """Mean and standard deviation (ddof 0) of `x[mask]` (`count` true entries, a traced
    int), as `jnp.mean` / `jnp.std` of the `count` values compile for a constant count: XLA
    rewrites a division by a constant into a multiplication by its float32 reciprocal, and the
    masked-out entries add zeros, so the two agree bit for bit (tests/adapt/test_tscem.py)."""
    inv = 1.0 / count.astype(jnp.float32)
    mean = jnp.sum(jnp.where(mask, x, 0.0)) * inv
    var = jnp.sum(jnp.square(jnp.where(mask, x - mean, 0.0))) * inv
    return mean, jnp.sqrt(var)


def _tell_impl(
    cfg: TSCEM,
    state: TSCEMState,
    k: jax.Array,
    beta: jax.Array,
    fitness: jax.Array,
    elites: jax.Array,
) -> TSCEMState:
    fitness = jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)
    elite_fit, idx = jax.lax.top_k(fitness, cfg.elites)
    count = jnp.clip(elites, 1, cfg.elites)
    mask = jnp.arange(cfg.elites) < count  # the first `count` of the sorted top
    k_mean, k_std = _masked_mean_std(k[idx].astype(jnp.float32), mask, count)
    b_e = beta[idx]
    b_mean, b_std = _masked_mean_std(b_e, mask, count)
    a = cfg.alpha
    mu_k = a * state.mu_k + (1 - a) * k_mean
    sigma_k = a * state.sigma_k + (1 - a) * k_std
    mu_b = a * state.mu_beta + (1 - a) * b_mean
    sigma_b = a * state.sigma_beta + (1 - a) * b_std
    improved = elite_fit[0] > state.best_fitness
    return state.replace(
        mu_k=mu_k,
        sigma_k=jnp.maximum(sigma_k, cfg.min_sigma_k),
        mu_beta=mu_b,
        sigma_beta=jnp.maximum(sigma_b, cfg.min_sigma_beta),
        best_fitness=jnp.where(improved, elite_fit[0], state.best_fitness),
        best_k=jnp.where(improved, k[idx[0]].astype(jnp.int32), state.best_k),
        best_beta=jnp.where(improved, b_e[0], state.best_beta),
        generation=state.generation + 1,
    )


_init = jax.jit(_init_impl, static_argnums=0)
_ask = jax.jit(_ask_impl, static_argnums=0)
_tell = jax.jit(_tell_impl, static_argnums=0)
