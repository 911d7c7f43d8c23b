"""The three reward sources of the CQL baselines (Sec. 4.2), as pluggable functions.

Every source is a `RewardSource` with two views of one score of a padded batch of robot
executions `robot: Priors [B, T, ...]` (tcp as the wrist, `K = 1`):

- `frames(robot, key) -> [B, T]` per-frame rewards, what CQL's Bellman backup consumes (the
  reward of the transition into frame `t` is `frames[:, t]`; padding gets 0);
- `fitness(robot, key) -> [B]` the trajectory score (higher is better), what TS-CEM ranks
  (`cia_jax.adapt.host.TrialRunner(fitness_fn=...)`).

Sources:

- `cls_source`: CLS, the log-odds of "human" of a human-vs-robot video classifier
  (`cia_jax.baselines.cls.log_odds`; a monotone map of `p(human)`, so it ranks as `p(human)`
  does but does not flatten to 0 on confidently classified rollouts); a sparse reward given at
  the last valid frame, as in the classifier rewards the paper follows (Concept2Robot, R3M's
  task classifier).
- `alignment_source`: distance in a learned alignment representation, per frame
  `-|| n(z^r_t) - n(z^h_nn(t)) ||^2` (the summand of Eq. reward; `nn` by cosine) averaged
  over `n_demos` human demonstrations drawn by `key`. Used with the CASA encoder
  (`cia_jax.align.peers` method "casa") for CQL-CASA and with the IAAformer for CQL-ours; its
  `fitness` is the per-frame mean, i.e. exactly `cia_jax.adapt.reward.alignment_fitness`.

Rotations are unwrapped in time first (idempotent on already unwrapped sequences), as the
adapt stage does before scoring.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cia_jax.adapt.reward import embed_batch
from cia_jax.align.losses import normalize
from cia_jax.align.model import IAAConfig
from cia_jax.baselines import cls
from cia_jax.kinematics.rotations import unwrap_axis_angle
from cia_jax.priors.format import Priors


@dataclasses.dataclass(frozen=True)
class RewardSource:
    """A named reward: per-frame `frames(robot, key) -> [B, T]` and `fitness(robot, key) -> [B]`."""

    name: str
    frames: Callable[[Priors, jax.Array], np.ndarray]
    fitness: Callable[[Priors, jax.Array], np.ndarray]


def _unwrap(robot: Priors) -> Priors:
    return robot.replace(wrist_rot=jax.vmap(unwrap_axis_angle)(robot.wrist_rot))


def frame_distances(z_r: jax.Array, mask_r: jax.Array, z_h: jax.Array, mask_h: jax.Array):
    """`[T]` per-frame `|| n(z_r[t]) - n(z_h[nn(t)]) ||^2` (0 on padding), `nn` by cosine."""
    a, b = normalize(z_r), normalize(z_h)
    cos = jnp.where(mask_h[None, :].astype(bool), a @ b.T, -jnp.inf)
    nn = jnp.argmax(cos, axis=1)
    return jnp.sum((a - b[nn]) ** 2, axis=-1) * mask_r


@functools.partial(jax.jit, static_argnames=("config", "n_demos"))
def alignment_frame_rewards(
    params, robot: Priors, z_human, mask_human, key, config: IAAConfig, n_demos: int = 4
) -> jax.Array:
    """`[B, T]` negated per-frame alignment distances, averaged over `n_demos` random demos."""
    idx = jax.random.choice(key, z_human.shape[0], (n_demos,), replace=n_demos > z_human.shape[0])
    z_r = embed_batch(params, robot, config)
    per = jax.vmap(
        lambda z, m: jax.vmap(frame_distances, in_axes=(None, None, 0, 0))(
            z, m, z_human[idx], mask_human[idx]
        )
    )(z_r, robot.mask.astype(jnp.float32))  # [B, n_demos, T]
    return -jnp.mean(per, axis=1)


def alignment_source(name: str, params, config: IAAConfig, z_human, mask_human, n_demos: int = 4):
    """Alignment-distance reward in the representation of `params` (IAAformer or CASA)."""

    def frames(robot, key):
        return np.asarray(
            alignment_frame_rewards(
                params, _unwrap(robot), z_human, mask_human, key, config, n_demos
            )
        )

    def fitness(robot, key):
        r = frames(robot, key)
        m = np.asarray(robot.mask, np.float32)
        return r.sum(1) / np.maximum(m.sum(1), 1.0)

    return RewardSource(name, frames, fitness)


def cls_source(params: cls.ClassifierParams, name: str = "cls") -> RewardSource:
    """CLS reward: log-odds of "human" of the classifier; per frame, all of it at the last
    valid frame."""
    score = jax.jit(cls.log_odds)

    def fitness(robot, key):
        return np.asarray(score(params, _unwrap(robot)))

    def frames(robot, key):
        p = fitness(robot, key)
        m = np.asarray(robot.mask, bool)
        out = np.zeros(m.shape, np.float32)
        last = m.shape[1] - 1 - np.argmax(m[:, ::-1], axis=1)
        out[np.arange(m.shape[0]), last] = p
        return out

    return RewardSource(name, frames, fitness)


__all__ = [
    "RewardSource",
    "frame_distances",
    "alignment_frame_rewards",
    "alignment_source",
    "cls_source",
]
