"""The offline data set of robot rollouts the CQL baselines learn from, and the CQL policies.

Collection (`collect`): `layouts` training scenes drawn from a seed stream disjoint from the
demonstrations' and the evaluation layouts'; per scene `per_layout` trajectories of TrajGAN:
a fraction `random_fraction` from prior latents `v ~ N(0, I)`, the rest perturbations of the
inverted latent along the semantic directions, `v_init + beta n_k` with `k` uniform and
`beta ~ N(0, beta_sigma)` (the same edits TS-CEM makes), so the data holds near-misses and
successes as a robot's logged rollouts would. Each trajectory is executed in MuJoCo C on the
scene as modelled (`cia_jax.sim.rollout.rollout_c`, the twin of the MJX rollout: on this CPU it
is ~20x faster per rollout than MJX), recording the robot priors of every step. With
`plan_dt` given, every sample is first mapped to its feasible plan
(`cia_jax.adapt.feasible.feasible_plans`), exactly as CIA's TrialRunner does with `plan_dt`,
so the data holds what the controller can command and `Rollouts.trajs` are those plans.

Learning (`train_policy`): every trajectory gives `T - 1` transitions (`policy.transitions`,
features "cql"); the reward of the transition into row `t + 1` is the source's per-frame
reward of frame `t + 1` (`cia_jax.baselines.rewards`), and the last transition is terminal.
The learned deterministic actor is rolled out open loop from the medoid start row of the data
(`policy.medoid_start`, the same rule as BC's).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from cia_jax.baselines import cql
from cia_jax.baselines import policy as pol
from cia_jax.priors.format import Priors
from cia_jax.tasks import robot_command
from cia_jax.trajgan import inversion
from cia_jax.trajgan.train import generate


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
    """Size and make-up of the offline data set."""

    layouts: int = 16
    per_layout: int = 12
    random_fraction: float = 0.25
    beta_sigma: float = 1.5


@struct.dataclass
class Rollouts:
    """Executed trajectories (numpy / jax arrays, leading `[N]`).

    Attributes:
      trajs: `[N, T, 7]` commanded trajectories (anchor frame).
      contacts: `[N, 3]` the scene's contact target (`contact_tcp`), anchor frame, metres.
      priors: robot priors `[N, T, ...]` of the executions.
      success: `[N]` bool task success (reported, never used for learning).
      scene: `[N]` int index of the scene.
    """

    trajs: jax.Array
    contacts: jax.Array
    priors: Priors
    success: jax.Array
    scene: jax.Array


def candidate_latents(gan, directions, target, key, n: int, cfg: DatasetConfig) -> jax.Array:
    """`[n, 8]` latents for one scene whose contact target is `target [3]` (see module)."""
    k_inv, k_r, k_k, k_b = jax.random.split(key, 4)
    inv = inversion.invert(gan, jnp.asarray(target)[None], k_inv)
    n_rand = int(round(n * cfg.random_fraction))
    rand = jax.random.normal(k_r, (n_rand, inv.v.shape[1]))
    kk = jax.random.randint(k_k, (n - n_rand,), 0, directions.shape[0])
    beta = cfg.beta_sigma * jax.random.normal(k_b, (n - n_rand,))
    beta = beta.at[0].set(0.0)  # the inverted latent itself
    edits = inv.v[0][None] + beta[:, None] * directions[kk]
    return jnp.concatenate([edits, rand])


def collect(
    task: str,
    gan,
    directions,
    cfg: DatasetConfig,
    substeps: int,
    contact_target: Callable,
    key: jax.Array,
    progress: Callable[[str], None] = print,
    plan_dt: float | None = None,
) -> Rollouts:
    """Collects `cfg.layouts * cfg.per_layout` rollouts (see module; `plan_dt`: seconds per
    trajectory row, None executes the TrajGAN samples as they are)."""
    from cia_jax.sim import scenes
    from cia_jax.sim.rollout import rollout_c

    gen = jax.jit(jax.vmap(lambda v: generate(gan, v)))
    trajs, contacts, priors, success, scene = [], [], [], [], []
    t0 = time.time()
    for i in range(cfg.layouts):
        k_lay, k_lat = jax.random.split(jax.random.fold_in(key, i))
        layout = scenes.sample_layout(task, k_lay)
        target = np.asarray(contact_target(layout), np.float32)
        batch = gen(candidate_latents(gan, directions, target, k_lat, cfg.per_layout, cfg))
        starts = [None] * len(batch)
        if plan_dt is not None:
            from cia_jax.adapt.feasible import feasible_plans_and_starts

            batch, starts = feasible_plans_and_starts(batch, plan_dt)
        batch = np.asarray(batch)
        for tr, q0 in zip(batch, starts, strict=True):
            res = rollout_c(task, layout, robot_command(task, tr), substeps, q0=q0)
            trajs.append(tr)
            contacts.append(target)
            priors.append(res.priors)
            success.append(bool(res.success))
            scene.append(i)
        done = i + 1
        eta = (time.time() - t0) / done * (cfg.layouts - done)
        progress(
            f"  [offline data] scene {done}/{cfg.layouts}: {len(trajs)} rollouts, "
            f"success {np.mean(success):.2f} (ETA {eta:.0f} s)"
        )
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *priors)
    return Rollouts(
        np.stack(trajs), np.stack(contacts), stacked, np.array(success), np.array(scene)
    )


def transitions(rollouts: Rollouts, frame_rewards: np.ndarray) -> dict:
    """Physical-unit transitions of all rollouts: dict of `obs [M, 8]`, `act [M, 7]`,
    `rew [M]`, `next_obs [M, 8]`, `done [M]` with `M = N (T - 1)`."""
    trajs = jnp.asarray(rollouts.trajs, jnp.float32)
    obs, act, nxt = jax.vmap(lambda tr, c: pol.transitions("cql", tr, c))(
        trajs, jnp.asarray(rollouts.contacts)
    )
    n, t1 = obs.shape[:2]
    done = np.zeros((n, t1), np.float32)
    done[:, -1] = 1.0
    rew = np.asarray(frame_rewards, np.float32)[:, 1:]
    flat = lambda x: np.asarray(x).reshape(n * t1, *np.shape(x)[2:])
    return {
        "obs": flat(obs),
        "act": flat(act),
        "rew": flat(rew),
        "next_obs": flat(nxt),
        "done": flat(done),
    }


@struct.dataclass
class CQLPolicy:
    """A trained CQL actor with its unit scaling and rollout start row."""

    state: cql.CQLState
    scaling: cql.Scaling
    start: jax.Array  # [7]
    config: cql.CQLConfig = struct.field(pytree_node=False)


def train_policy(
    config: cql.CQLConfig, rollouts: Rollouts, frame_rewards: np.ndarray, key
) -> tuple:
    """CQL on the rollouts with per-frame rewards `[N, T]`; returns `(CQLPolicy, metrics)`."""
    tr = transitions(rollouts, frame_rewards)
    scaling = cql.fit_scaling(jnp.asarray(tr["obs"]), jnp.asarray(tr["act"]))
    data = cql.make_dataset(tr["obs"], tr["act"], tr["rew"], tr["next_obs"], tr["done"], scaling)
    state, metrics = cql.train(config, data, key)
    start = pol.medoid_start(jnp.asarray(rollouts.trajs, jnp.float32))
    return CQLPolicy(state, scaling, start, config), {k: float(v) for k, v in metrics.items()}


def _rollout(p: CQLPolicy, contact: jax.Array, steps: int) -> jax.Array:
    return pol.rollout(
        cql.physical_policy(p.config, p.state, p.scaling), "cql", contact, p.start, steps
    )


rollout = jax.jit(_rollout, static_argnames=("steps",))
rollout.__doc__ = (
    """`[steps, 7]` open-loop trajectory of a `CQLPolicy` for contact point `contact [3]`."""
)


__all__ = [
    "DatasetConfig",
    "Rollouts",
    "candidate_latents",
    "collect",
    "transitions",
    "CQLPolicy",
    "train_policy",
    "rollout",
]
