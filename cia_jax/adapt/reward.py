"""The alignment reward (Eq. reward): how well a robot execution aligns with human demos.

`Rew = sum_t || z^r_t - z_hat^h_t ||^2`, `z_hat^h_t` the nearest-neighbour frame of `z^r_t` in a
randomly chosen human demonstration, computed on IAAformer embeddings. We use the per-frame
mean (`cia_jax.align.selection.alignment_distance`, length-independent) averaged over several
randomly chosen demonstrations, and return `fitness = -distance` (higher is better), the
convention of `cia_jax.adapt.tscem`.

`distance` (static; the names of `adapt.config.REWARDS`, `AdaptConfig.reward`) picks the
per-demonstration distance:

- `"one_sided"`: the paper's Eq. reward (robot -> human,
  `cia_jax.align.selection.alignment_distance`). An execution that stays in the
  demonstration's rest or approach frames (a static hand, a reach-and-hold) finds near human
  frames for every one of its frames and scores as well as a success.
- `"two_sided"` (these functions' default; the run's, `AdaptConfig.reward`, is `"outcome"`):
  also the human -> robot direction (`two_sided_distance`), so
  every phase of the demonstration must be covered by some robot frame.
- `"outcome"`: both directions over the last quarter of each video only, each matched in the
  whole other video (`outcome_distance`): the execution must end as the demonstration ends.
  Within a trial the candidates share the rest and approach phases, which the whole-video
  distances average in; the task's effect (the door shut, the drawer in) is in the end phase.
  The run's default (README, "Adapt").

`resample` (static; `(robot_hz, human_hz)` or None) puts the robot executions on the human
videos' clock before they are embedded (`cia_jax.priors.resample`): a robot execution is one
row per plan step (12.5 Hz by default), a human video 30 fps, and the IAAformer reads
per-frame velocities and a receptive field of `window` frames. `experiments.run` passes it
with `align.frame_rate = "human"` (its default).

The departures from the paper are named, with their measured effect, in the README.

`AlignmentReward` is `alignment_fitness` with its data bound, as a pytree: the weights and
embeddings are leaves (arguments of whatever program traces it, not constants baked in) and
the configuration is static, so one object scores on the host and inside `jit` / `shard_map`
alike (`cia_jax.adapt.evaluate`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from cia_jax.align.model import IAAConfig, embed
from cia_jax.align.selection import alignment_distance, outcome_distance, two_sided_distance
from cia_jax.priors.format import Priors
from cia_jax.priors.resample import resample_batch

# `AdaptConfig.reward` name -> per-demonstration distance `(z_r, z_h, mask_r, mask_h) -> []`.
DISTANCES = {
    "two_sided": two_sided_distance,
    "one_sided": alignment_distance,
    "outcome": outcome_distance,
}

# Frames embedded together in one step of `embed_batch`'s loop over the batch. The IAAformer's
# activations are `[frames, window, dim]` per layer: a whole population at once (1,024 rollouts
# x 64 frames x 9 x 64 floats, 151 MB a tensor) streams every layer through main memory, while
# chunks of ~1,024 frames stay in cache. Measured on 2 Zen 4 cores, 1,024 x 64 frames, default
# IAAConfig: one batch 8.5-9.7 s, chunks of 8 / 16 / 32 videos 5.4 / 4.8-5.3 / 5.1 s, with
# embeddings bit for bit equal to the one batch's (tests/adapt/test_reward.py checks the chunked
# embeddings against each video's own `embed`).
EMBED_CHUNK_FRAMES = 1024


@functools.partial(jax.jit, static_argnames=("config",))
def embed_batch(params: dict, priors: Priors, config: IAAConfig) -> jax.Array:
    """`[B, T, D]` embeddings of a padded batch of priors `[B, T, ...]`, computed in chunks of
    `max(1, EMBED_CHUNK_FRAMES // T)` videos (`jax.lax.map`; one vmapped batch where `B` is
    smaller)."""
    b, t = priors.mask.shape
    chunk = max(1, EMBED_CHUNK_FRAMES // t)
    if b <= chunk:
        return jax.vmap(embed, in_axes=(None, 0, None))(params, priors, config)
    return jax.lax.map(lambda x: embed(params, x, config), priors, batch_size=chunk)


@functools.partial(jax.jit, static_argnames=("config", "n_demos", "distance", "resample"))
def alignment_fitness(
    params: dict,
    robot: Priors,
    z_human: jax.Array,
    mask_human: jax.Array,
    key: jax.Array,
    config: IAAConfig,
    n_demos: int = 4,
    distance: str = "two_sided",
    resample: tuple[float, float] | None = None,
) -> jax.Array:
    """Fitness `[B]` of robot executions `robot [B, T, ...]` against human embeddings.

    Args:
      params: IAAformer parameters.
      robot: padded batch of robot priors (tcp as the wrist, `K = 1`).
      z_human: `[H, T_h, D]` embeddings of the human demonstrations; `mask_human` `[H, T_h]`.
      key: picks the `n_demos` demonstrations (the same ones for every execution of a call, so
        that candidates of one iteration are ranked on equal terms).
      config: the IAAformer config (static).
      n_demos: demonstrations averaged over (static).
      distance: a name of `DISTANCES` (static): "two_sided", "one_sided" (the paper's) or
        "outcome".
      resample: `(robot_hz, human_hz)` (static): `robot` is resampled from its rate to the
        human videos' before it is embedded (`priors.resample.resample_batch`); None embeds
        it as it is.

    Returns:
      `[B]` negated mean alignment distance (in `[-4, 0]`; higher is better).
    """
    if distance not in DISTANCES:
        raise ValueError(f"alignment_fitness: distance {distance!r}; valid: {', '.join(DISTANCES)}")
    idx = jax.random.choice(key, z_human.shape[0], (n_demos,), replace=n_demos > z_human.shape[0])
    if resample is not None:
        robot = resample_batch(robot, *resample)
    z_r = embed_batch(params, robot, config)
    dist = DISTANCES[distance]

    def one(z, m):
        d = jax.vmap(dist, in_axes=(None, 0, None, 0))(z, z_human[idx], m, mask_human[idx])
        return -jnp.mean(d)

    return jax.vmap(one)(z_r, robot.mask)


@struct.dataclass
class AlignmentReward:
    """`alignment_fitness` with its data bound: `reward(robot, key) -> fitness [B]`.

    Attributes:
      params: IAAformer parameters.
      z_human: `[H, T_h, D]` human demonstration embeddings; `mask_human` `[H, T_h]`.
      config: the IAAformer config (static).
      n_demos: demonstrations averaged over (static).
      distance: a name of `DISTANCES` (static; "one_sided" is the paper's).
      resample: `(robot_hz, human_hz)` or None (static), as in `alignment_fitness`.
    """

    params: dict
    z_human: jax.Array
    mask_human: jax.Array
    config: IAAConfig = struct.field(pytree_node=False)
    n_demos: int = struct.field(pytree_node=False, default=4)
    distance: str = struct.field(pytree_node=False, default="two_sided")
    resample: tuple[float, float] | None = struct.field(pytree_node=False, default=None)

    def __call__(self, robot: Priors, key: jax.Array) -> jax.Array:
        return alignment_fitness(
            self.params,
            robot,
            self.z_human,
            self.mask_human,
            key,
            self.config,
            self.n_demos,
            distance=self.distance,
            resample=self.resample,
        )
