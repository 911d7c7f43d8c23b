"""One candidate evaluation's first half: latents -> `G(v)` -> feasible plans and their starts.

The host loop (`cia_jax.adapt.host.TrialRunner.plans`), the sharded TS-CEM iteration
(`cia_jax.parallel.tscem.make_mjx_evaluate`) and the TS-CEM benchmark (`benchmarks.tscem`)
all turn a latent population into what is rolled out and executed through this module, so the
three score the same trajectories from the same start joints:

    gens = vmap(G)(latents)                                  [B, steps, 7]
    plans, starts = feasible_plans_and_starts(gens, dt)      [B, steps, 7], [B, 6]

`candidate_plans` composes the two jitted pieces on the host (the host loop's exact numbers);
`candidate_plans_traced` is the same composition for use inside a caller's own `jit` /
`shard_map` (the sharded iteration), where XLA may fuse it.
"""

from __future__ import annotations

import functools

import jax

from cia_jax.adapt.feasible import feasible_plan_and_start, feasible_plans_and_starts
from cia_jax.trajgan.train import TrajGANParams, generate


@functools.cache
def _generate_batch():
    return jax.jit(jax.vmap(generate, in_axes=(None, 0)))


def generate_batch(gan: TrajGANParams, latents: jax.Array) -> jax.Array:
    """`[B, steps, 7]` trajectories `G(v)` of latents `[B, 8]` (jitted, cached)."""
    return _generate_batch()(gan, latents)


def candidate_plans(
    gan: TrajGANParams, latents: jax.Array, dt: float | None
) -> tuple[jax.Array, jax.Array, jax.Array | None]:
    """`(gens [B, steps, 7], plans [B, steps, 7], starts [B, 6] | None)` of latents `[B, 8]`.

    `dt` is the control period of one trajectory row (seconds); None executes `G(v)` as it is
    (the paper's loop): then `plans is gens` and `starts` is None (whoever executes a plan
    finds its start branch, `cia_jax.sim.control.start_joints`).
    """
    gens = generate_batch(gan, latents)
    if dt is None:
        return gens, gens, None
    plans, starts = feasible_plans_and_starts(gens, dt)
    return gens, plans, starts


def candidate_plans_traced(
    gan: TrajGANParams, latents: jax.Array, dt: float
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """`candidate_plans` with a period, as one traceable function (no host round trip)."""
    gens = jax.vmap(generate, in_axes=(None, 0))(gan, latents)
    plans, starts = jax.vmap(lambda g: feasible_plan_and_start(g, dt))(gens)
    return gens, plans, starts


__all__ = ["generate_batch", "candidate_plans", "candidate_plans_traced"]
