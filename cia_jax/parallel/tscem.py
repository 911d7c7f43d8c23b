"""One TS-CEM iteration with the candidates sharded over devices, and the MJX evaluation.

`sharded_iteration` is `cia_jax.adapt.tscem` spread over a one-axis mesh:

1. `TSCEM.ask` with the (replicated) key: every device draws the same `[P, 8]` candidates as
   one device would (the draw is a few hundred numbers; it is not worth splitting);
2. `shard_map`: device `d` evaluates its slice `P / n` of the candidates where they live
   (with `make_mjx_evaluate`: the host loop's evaluation `cia_jax.adapt.evaluate.evaluate`
   with MJX rollouts: TrajGAN generate, feasible plans, rollout, IAAformer reward), keeps
   its local top `m = min(elites, P / n)` by fitness, and only these are `all_gather`ed;
3. `TSCEM.tell` on the `n * m` gathered local winners. Every global elite is among its own
   device's top `m`: an element outside it is beaten by `m` others on its device, which for
   `m = elites` excludes it from the global top `elites` (for `m = P / n` every
   candidate is a local winner). `lax.top_k` breaks ties towards the lower index, locally and
   on the device-major gathered list alike, so the elites, their order and the refit
   distribution equal the single-device `iteration` exactly, up to the evaluation's own
   floating point (XLA may round differently at a different batch size).

`evaluate_fn(aux, latents [B_local, 8], key) -> fitness [B_local]` (higher is better;
non-finite ranks last), or a pytree with a `fitness` field (`cia_jax.adapt.evaluate.Scored`:
the plans, priors and fitness), which then comes back in `metrics["evaluation"]`, batched
over the `P` candidates and sharded like them. Departure from the issue's sketch `latents ->
fitness`: the function also takes `aux`, a replicated pytree of everything it reads (network weights, human
embeddings, the scene layout), so that weights are arguments of the compiled program rather
than constants baked into it, and `key`, replicated, so that a reward that draws randomness
(`alignment_fitness` picks demonstrations) draws the same on every device.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from cia_jax.adapt import evaluate as evaluation
from cia_jax.adapt.reward import AlignmentReward
from cia_jax.adapt.tscem import TSCEM, TSCEMState
from cia_jax.align.model import IAAConfig
from cia_jax.parallel.mesh import check_divisible, mesh_axis, replicated
from cia_jax.sim import model as sim_model
from cia_jax.sim import scenes
from cia_jax.trajgan.train import TrajGANParams

EvaluateFn = Callable[[object, jax.Array, jax.Array], object]


def _fitness(out) -> jax.Array:
    """The `[B]` fitness of an `evaluate_fn` result (the array, or its `fitness` field)."""
    return out.fitness if hasattr(out, "fitness") else out


def _extra(out) -> dict:
    """`{"evaluation": out}` where `evaluate_fn` returned more than the fitness."""
    return {"evaluation": out} if hasattr(out, "fitness") else {}


def _split(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    k_ask, k_eval = jax.random.split(key)
    return k_ask, k_eval


def _metrics(fitness: jax.Array) -> dict:
    finite = jnp.isfinite(fitness)
    return {
        "best_fitness": jnp.max(jnp.where(finite, fitness, -jnp.inf)),
        "mean_fitness": jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(finite.sum(), 1),
        "n_finite": finite.sum().astype(jnp.int32),
    }


def _single_impl(strategy, evaluate_fn, state, key, aux):
    k_ask, k_eval = _split(key)
    cand, k, beta, _ = strategy.ask(state, k_ask)
    out = evaluate_fn(aux, cand, k_eval)
    fitness = _fitness(out)
    fit = jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)
    elite_fit, idx = jax.lax.top_k(fit, strategy.elites)
    new_state = strategy.tell(state, k, beta, fitness)
    metrics = {**_metrics(fitness), "fitness": fitness, **_extra(out)}
    return new_state, cand[idx], elite_fit, metrics


@functools.partial(jax.jit, static_argnums=(0, 1))
def _single(strategy, evaluate_fn, state, key, aux):
    return _single_impl(strategy, evaluate_fn, state, key, aux)


def iteration(
    strategy: TSCEM, state: TSCEMState, key: jax.Array, evaluate_fn: EvaluateFn, aux=None
):
    """The single-device reference: `ask` -> `evaluate_fn` on all `P` candidates -> `tell`.

    Args:
      strategy: the static `TSCEM` configuration (`population` = P).
      state: the current search distribution.
      key: PRNG key, split into the `ask` key and the evaluation key.
      evaluate_fn: `fn(aux, latents [B, 8], key) -> fitness [B]` (or a pytree with a
        `fitness` field, e.g. `Scored`); hashed by identity (keep one function object per
        evaluator, or it recompiles).
      aux: pytree `evaluate_fn` reads (weights, embeddings, layout).

    Returns:
      `(new_state, elite_latents [E, 8], elite_fitness [E], metrics)`, elites best first
      (E = `elites`, non-finite fitness reported as -inf); metrics: `best_fitness`,
      `mean_fitness` (over finite ones), `n_finite`, `fitness [P]`, and `evaluation` (what
      `evaluate_fn` returned, batched over `P`) where it returned more than the fitness.
    """
    return _single(strategy, evaluate_fn, state, key, aux)


def _sharded_impl(strategy, evaluate_fn, mesh, state, key, aux):
    axis = mesh_axis(mesh)
    b_local = check_divisible(strategy.population, mesh, "sharded_iteration population")
    m = min(strategy.elites, b_local)
    k_ask, k_eval = _split(key)
    cand, k, beta, _ = strategy.ask(state, k_ask)  # replicated: the single-device draw

    def local(aux, cand, k, beta, key):
        out = evaluate_fn(aux, cand, key)
        fitness = _fitness(out)
        fit = jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)
        top, idx = jax.lax.top_k(fit, m)
        finite = jnp.isfinite(fitness)
        stats = (
            jax.lax.pmax(jnp.max(fit), axis),
            jax.lax.psum(jnp.sum(jnp.where(finite, fitness, 0.0)), axis),
            jax.lax.psum(finite.sum().astype(jnp.int32), axis),
        )
        return (top, k[idx], beta[idx], cand[idx]), stats, out

    # The local winners come out as `[n * m]` arrays sharded device-major over the data axis;
    # the global top-k below reads them whole, so XLA all-gathers these `n * m` rows (and
    # nothing else: the `[P]` fitness stays sharded).
    winners, stats, out = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P(), P(axis), P(axis), P(axis), P()),
        out_specs=((P(axis), P(axis), P(axis), P(axis)), (P(), P(), P()), P(axis)),
        # `evaluate_fn` is arbitrary code: the MJX rollout's IK `fori_loop` starts from
        # unvarying constants and would need `pcast`s inside cia_jax.sim to pass the
        # varying-manual-axes type check. Nothing here is differentiated, and the only
        # outputs declared replicated are results of psum / pmax.
        check_vma=False,
    )(aux, cand, k, beta, k_eval)
    rep = replicated(mesh)
    top_g, k_g, beta_g, cand_g = jax.lax.with_sharding_constraint(winners, rep)
    gathered = dataclasses.replace(strategy, population=top_g.shape[0])
    elite_fit, idx = jax.lax.top_k(top_g, strategy.elites)
    new_state = gathered.tell(state, k_g, beta_g, top_g)
    best, total, n_finite = stats
    metrics = {
        "best_fitness": best,
        "mean_fitness": total / jnp.maximum(n_finite, 1),
        "n_finite": n_finite,
        "fitness": _fitness(out),  # [P], stays sharded over the data axis
        **_extra(out),  # sharded likewise
    }
    return new_state, cand_g[idx], elite_fit, metrics


@functools.cache
def _sharded_jit(strategy: TSCEM, evaluate_fn: EvaluateFn, mesh: Mesh):
    rep = replicated(mesh)
    return jax.jit(
        functools.partial(_sharded_impl, strategy, evaluate_fn, mesh),
        in_shardings=(rep, rep, rep),
        out_shardings=(rep, rep, rep, None),
    )


def sharded_iteration(
    strategy: TSCEM,
    state: TSCEMState,
    key: jax.Array,
    evaluate_fn: EvaluateFn,
    mesh: Mesh,
    aux=None,
):
    """One TS-CEM iteration with the `P` candidates split over the devices of `mesh`.

    Same arguments and results as `iteration`, plus the one-axis `mesh`; `P` must be a
    multiple of `mesh.size`. The state, elites and scalar metrics come back replicated;
    `metrics["fitness"]` `[P]` (and `metrics["evaluation"]`) stay sharded over the data axis
    (read them only if needed).
    Equal to `iteration(strategy, state, key, evaluate_fn, aux)` (see the module docstring).
    One compiled program per `(strategy, evaluate_fn, mesh)`.

    Raises:
      ValueError: `strategy.population` is not divisible by the number of devices.
    """
    check_divisible(strategy.population, mesh, "sharded_iteration population")
    return _sharded_jit(strategy, evaluate_fn, mesh)(state, key, aux)


# --- the real evaluation: the host loop's, with MJX rollouts -------------------------------


@struct.dataclass
class MJXAux:
    """What `make_mjx_evaluate`'s function reads (replicated on every device).

    Attributes:
      gan: the trained generator (`TrajGANParams`; its config is static).
      iaa_params: IAAformer parameters.
      z_human: `[H, T_h, D]` human demonstration embeddings; `mask_human` `[H, T_h]`.
      layout: the scene layout (`scenes.Layout`, unbatched) the candidates are rolled out in.
    """

    gan: TrajGANParams
    iaa_params: dict
    z_human: jax.Array
    mask_human: jax.Array
    layout: scenes.Layout


@functools.cache
def make_mjx_evaluate(
    task: str,
    substeps: int,
    iaa_config: IAAConfig,
    n_demos: int = 4,
    distance: str = "two_sided",
    resample: tuple[float, float] | None = None,
) -> EvaluateFn:
    """`evaluate_fn(aux: MJXAux, latents [B, 8], key) -> Scored [B]` of the adaptation loop.

    The host loop's evaluation, `cia_jax.adapt.evaluate.evaluate`, traced: TrajGAN
    `generate`, the feasible plans and their start joints at the control period
    `substeps * model.TIMESTEP` (what the host loop plans with `plan_dt`), `robot_command`,
    the MJX batched rollout (`evaluate.simulator(task, substeps, "mjx")`, the host's MJX
    simulator) in `aux.layout`, rotations unwrapped, and the alignment reward
    (`AlignmentReward` of `aux`'s weights and embeddings, `n_demos` demonstrations drawn with
    `key`, `distance` and `resample` as there). Its `fitness` is what `sharded_iteration` ranks. Cached, so
    equal arguments give the same function object (and reuse the compiled iteration).
    """
    scenes.check_task(task)
    dt = substeps * sim_model.TIMESTEP
    simulate = evaluation.simulator(task, substeps, "mjx")

    def evaluate(aux: MJXAux, latents: jax.Array, key: jax.Array) -> evaluation.Scored:
        reward = AlignmentReward(
            aux.iaa_params, aux.z_human, aux.mask_human, iaa_config, n_demos, distance, resample
        )
        return evaluation.evaluate(task, dt, simulate, reward, aux.gan, aux.layout, latents, key)

    return evaluate
