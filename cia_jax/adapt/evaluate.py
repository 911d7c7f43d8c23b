"""One candidate evaluation: a latent population to scored, feasible plans.

The host loop (`cia_jax.adapt.host.TrialRunner`), the sharded TS-CEM iteration
(`cia_jax.parallel.tscem.make_mjx_evaluate`) and the TS-CEM benchmark (`benchmarks.tscem`)
all score a population through `evaluate`, so the three roll out and score the same
trajectories from the same start joints:

    gens, plans, starts = candidate_plans(gan, latents, dt)     G(v), feasible plans, [B, 6]
    priors, success = simulate(layouts, robot_command(task, plans), starts)
    priors = unwrap rotations in time (as the human priors are)
    fitness = score(priors, key)                                 [B], higher is better

What differs between the callers is an argument, not a copy of the chain:

- `simulate`: the host's callable (`TrialRunner`'s, batched MJX or its MuJoCo C twin), or a
  traceable MJX one inside `jit` / `shard_map` (`simulator(task, substeps, "mjx")`);
- `score`: `cia_jax.adapt.reward.AlignmentReward` (a pytree, so its weights are arguments of
  a traced program), or any `fn(priors, key) -> [B]` on the host (the ablations'
  `fitness_fn`).

Run on the host, `evaluate` calls the jitted pieces one after another (`candidate_plans`, the
simulator, `alignment_fitness`): those are the host loop's numbers. Traced (`evaluate_jit`, or
inside the caller's `shard_map`) the same pieces are inlined into one program. `dt = None`
skips the feasible-plan stage (the paper's loop, `G(v)` executed as it is; starts None).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from cia_jax.adapt.candidates import candidate_plans
from cia_jax.kinematics.rotations import unwrap_axis_angle
from cia_jax.priors.format import Priors
from cia_jax.sim import scenes
from cia_jax.sim.rollout import make_batched_simulator
from cia_jax.tasks import robot_command
from cia_jax.trajgan.train import TrajGANParams

Simulate = Callable[[scenes.Layout, jax.Array, "jax.Array | None"], tuple[Priors, jax.Array]]
Score = Callable[[Priors, jax.Array], jax.Array]


@struct.dataclass
class Scored:
    """A scored population (every field batched over the `B` candidates, in `latents` order).

    Attributes:
      generated: `[B, steps, 7]` `G(v)`.
      plans: `[B, steps, 7]` what is rolled out and executed (the feasible plans; `generated`
        itself when there is no plan period).
      starts: `[B, 6]` the plans' carried start joints, or None (no plan period).
      priors: `[B, T]` the rollouts' robot priors, rotations unwrapped in time.
      success: `[B]` the rollouts' task success.
      fitness: `[B]` `score(priors, key)`.
    """

    generated: jax.Array
    plans: jax.Array
    starts: jax.Array | None
    priors: Priors
    success: jax.Array
    fitness: jax.Array


_unwrap_batch = jax.jit(jax.vmap(unwrap_axis_angle))


def unwrap_rotations(robot: Priors) -> Priors:
    """`robot` with its wrist rotations made continuous in time (`unwrap_axis_angle`, per row
    of the batch), as the human priors the reward compares against are. Jitted: called
    eagerly, its `lax.scan` compiled anew on every call (equal results, checked bit for bit
    on recorded executions)."""
    return robot.replace(wrist_rot=_unwrap_batch(robot.wrist_rot))


def evaluate(
    task: str,
    dt: float | None,
    simulate: Simulate,
    score: Score,
    gan: TrajGANParams,
    layout: scenes.Layout,
    latents: jax.Array,
    key: jax.Array,
) -> Scored:
    """Scores a latent population in one scene (pure as long as `simulate` and `score` are).

    Args:
      task: task name (what the robot is commanded, `cia_jax.tasks.robot_command`).
      dt: control period of one trajectory row (seconds): every `G(v)` is replaced by its
        feasible plan (`cia_jax.adapt.feasible`); None rolls out `G(v)` as it is.
      simulate: `fn(layouts [B], commands [B, steps, 7], starts [B, 6] | None) ->
        (Priors [B, T], success [B])`; traceable where `evaluate` is traced.
      score: `fn(priors [B, T], key) -> fitness [B]` of rotation-unwrapped priors; a
        pytree (`AlignmentReward`) where `evaluate` is traced with it as an argument.
      gan: the generator.
      layout: the (unbatched) scene layout every candidate is rolled out in.
      latents: `[B, 8]` candidate latents.
      key: the reward's key (which demonstrations it averages over).

    Raises:
      ValueError: `latents` is not `[B, 8]`-shaped (B >= 1).
    """
    shape = jnp.shape(latents)
    if len(shape) != 2 or shape[0] < 1:
        raise ValueError(f"evaluate: latents must be [B, latent_dim], got shape {list(shape)}")
    gens, plans, starts = candidate_plans(gan, latents, dt)
    layouts = jax.tree.map(lambda x: jnp.broadcast_to(x, (shape[0], *jnp.shape(x))), layout)
    robot, success = simulate(layouts, robot_command(task, plans), starts)
    robot = unwrap_rotations(robot)
    return Scored(gens, plans, starts, robot, success, score(robot, key))


def evaluate_many(
    task: str,
    dt: float | None,
    simulate: Callable,
    score: Score,
    gan: TrajGANParams,
    layouts: list,
    latents: list,
    keys: list,
) -> list[Scored]:
    """`evaluate` of several populations (one per trial: `layouts[i]`, `latents[i] [B_i, 8]`,
    `keys[i]`) with one simulator call over all of them, for the trials advanced together.

    `simulate` must take `segments` (`make_batched_simulator`'s, or `TrialRunner`'s): the
    plans, the unwrap and the reward run on each population alone, with the shapes `evaluate`
    gives it, and the rollouts together (MuJoCo C: the physics of all rows batched, its jitted
    controller and observer per segment; MJX on the CPU: per segment), so each population's
    `Scored` equals, bit for bit, what `evaluate` gives it alone (XLA's vectorised code can
    round a row differently in batches of different sizes). On an accelerator the MJX rows of
    all populations are one padded call (`make_batched_simulator`), equal to a population's
    own within rounding. A population of one is `evaluate` itself.
    """
    if not (len(layouts) == len(latents) == len(keys)) or not latents:
        raise ValueError(
            f"evaluate_many: {len(layouts)} layouts, {len(latents)} populations and "
            f"{len(keys)} keys; give one of each per trial (at least one)"
        )
    for lat in latents:
        shape = jnp.shape(lat)
        if len(shape) != 2 or shape[0] < 1:
            raise ValueError(f"evaluate: latents must be [B, latent_dim], got shape {list(shape)}")
    planned = [candidate_plans(gan, lat, dt) for lat in latents]
    sizes = [int(jnp.shape(lat)[0]) for lat in latents]
    lays = jax.tree.map(
        lambda *x: jnp.concatenate(x),
        *[
            jax.tree.map(lambda x, n=n: jnp.broadcast_to(x, (n, *jnp.shape(x))), lay)
            for lay, n in zip(layouts, sizes, strict=True)
        ],
    )
    plans = jnp.concatenate([p[1] for p in planned])
    starts = None if planned[0][2] is None else jnp.concatenate([p[2] for p in planned])
    robot, success = simulate(lays, robot_command(task, plans), starts, segments=sizes)
    out, a = [], 0
    for (gens, plan, start), n, key in zip(planned, sizes, keys, strict=True):
        part = jax.tree.map(lambda x, a=a, n=n: x[a : a + n], robot)
        part = unwrap_rotations(part)
        out.append(Scored(gens, plan, start, part, success[a : a + n], score(part, key)))
        a += n
    return out


evaluate_jit = jax.jit(evaluate, static_argnums=(0, 1, 2))
"""`evaluate` as one compiled program (`task`, `dt` and `simulate` static; `score` must be a
pytree such as `AlignmentReward`, `simulate` traceable and hashable, e.g. `simulator`'s)."""


@functools.cache
def simulator(task: str, substeps: int, rollouts: str = "auto") -> Simulate:
    """The `simulate` of `evaluate` from `cia_jax.sim.rollout.make_batched_simulator`:
    `fn(layouts [B], commands [B, steps, 7], starts [B, 6] | None) -> (Priors [B, T],
    success [B])`, the rollout compiled per `steps`. `rollouts="mjx"` is traceable (the
    sharded path's); `"c"` (MuJoCo C) and `"auto"` on a CPU run on the host only. Cached, so
    equal arguments give the same function object (a stable static argument)."""
    scenes.check_task(task)

    def simulate(layouts, commands, starts=None, segments=None):
        batched = make_batched_simulator(task, int(jnp.shape(commands)[1]), substeps, rollouts)
        res = batched(layouts, commands, starts, segments=segments)
        return res.priors, res.success

    return simulate


__all__ = ["Scored", "evaluate", "evaluate_many", "evaluate_jit", "simulator", "unwrap_rotations"]
