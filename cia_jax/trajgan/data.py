"""Training data for TrajGAN: fixed-length action trajectories and their normalisation.

A human video gives an action prior `[T, 7]` (wrist position, axis-angle rotation, contact
state; `Priors.action_traj()`) of varying length T. TrajGAN works on trajectories of a fixed
number of `steps`, so every video is resampled by linear interpolation over its valid
(masked) frames. Normalisation is per channel (pooled over videos and time steps) for the six
position/rotation channels; the gripper channel is left in [0, 1] (the generator produces it
through a sigmoid), i.e. its mean is 0 and its std is 1.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
from flax import struct

from cia_jax.priors.format import Priors, pad_batch

TRAJ_DIM = 7  # x, y, z (metres), axis-angle (radians), gripper state in [0, 1]
GRIPPER = 6  # index of the gripper channel


def resample_array(x: jax.Array, mask: jax.Array, steps: int = 64) -> jax.Array:
    """Linearly resamples the valid frames of a sequence to `steps` evenly spaced samples.

    The valid frames are the first `sum(mask)` frames (padding sits at the end, as written by
    `pad_priors`); frame 0 maps to sample 0 and the last valid frame to sample `steps - 1`.
    Axis-angle rotations are interpolated componentwise, which is accurate for the smooth,
    small per-frame rotation changes of a wrist (no wrap-around near pi is handled).

    Args:
      x: `[T, D]` sequence.
      mask: `[T]` bool, True on real frames (a prefix).
      steps: number of output samples (static).

    Returns:
      `[steps, D]` resampled sequence.
    """
    n = jnp.maximum(jnp.sum(mask.astype(jnp.int32)), 1)
    s = jnp.linspace(0.0, 1.0, steps) * (n - 1).astype(jnp.float32)
    i0 = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, jnp.maximum(n - 2, 0))
    i1 = jnp.minimum(i0 + 1, n - 1)
    frac = (s - i0.astype(jnp.float32))[:, None]
    return x[i0] * (1.0 - frac) + x[i1] * frac


def resample_traj(priors: Priors, steps: int = 64) -> jax.Array:
    """`[steps, 7]` action trajectory of one (possibly padded) video, resampled over its valid frames.

    Args:
      priors: one video's `Priors` (`[T, ...]`, padded or not); vmap for a padded batch.
      steps: number of output time steps (static).

    Returns:
      `[steps, 7]`: wrist position (anchor frame, metres), axis-angle rotation (radians),
      gripper (contact) state in [0, 1].
    """
    return resample_array(priors.action_traj(), priors.mask, steps)


def trajectories_from_priors(items: Sequence[Priors], steps: int = 64) -> jax.Array:
    """`[N, steps, 7]` training set from unpadded videos of different lengths."""
    batch = pad_batch(list(items))
    return jax.vmap(lambda p: resample_traj(p, steps))(batch)


@struct.dataclass
class Normalizer:
    """Per-channel affine normalisation `(tau - mean) / std` of `[..., 7]` trajectories.

    Attributes:
      mean: `[7]` channel means (0 for the gripper channel).
      std: `[7]` channel standard deviations (1 for the gripper channel).
    """

    mean: jax.Array
    std: jax.Array

    def normalize(self, tau: jax.Array) -> jax.Array:
        """`[..., 7]` trajectory to normalised units."""
        return (tau - self.mean) / self.std

    def denormalize(self, x: jax.Array) -> jax.Array:
        """`[..., 7]` normalised trajectory back to metres / radians / [0, 1]."""
        return x * self.std + self.mean


def fit_normalizer(data: jax.Array, min_std: float = 1e-3) -> Normalizer:
    """Channel mean/std of a `[N, steps, 7]` data set, pooled over videos and time steps.

    Args:
      data: `[N, steps, 7]` trajectories.
      min_std: floor on the std so that a (near) constant channel does not blow up.
    """
    flat = data.reshape(-1, data.shape[-1])
    mean = jnp.mean(flat, axis=0)
    std = jnp.maximum(jnp.std(flat, axis=0), min_std)
    mean = mean.at[GRIPPER].set(0.0)
    std = std.at[GRIPPER].set(1.0)
    return Normalizer(mean=mean, std=std)
