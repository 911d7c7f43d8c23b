"""The first stage of one candidate evaluation: latents -> `G(v)` -> feasible plans, starts.

    gens = vmap(G)(latents)                                  [B, steps, 7]
    plans, starts = feasible_plans_and_starts(gens, dt)      [B, steps, 7], [B, 6]

Two jitted pieces: called on the host they are the host loop's exact numbers; called inside a
caller's `jit` / `shard_map` they are inlined into its program. Every caller reaches this
through `cia_jax.adapt.evaluate.evaluate` (the host loop, the sharded TS-CEM, the benchmark),
except the host loop's plan of `G(v_init)` (`TrialRunner.plans`), which is not rolled out.
"""

from __future__ import annotations

import functools

import jax

from cia_jax.adapt.feasible import feasible_plans_and_starts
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


__all__ = ["generate_batch", "candidate_plans"]
